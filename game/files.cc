#include "game/files.h"

#include <fcntl.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include "game/check.h"

namespace goat {

namespace fs = std::filesystem;

namespace {
// Best effort: fsync a file or directory by path.
void SyncPath(const fs::path& p, bool directory) {
  const int fd = ::open(p.c_str(), directory ? O_RDONLY | O_DIRECTORY : O_RDONLY);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}
}  // namespace

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteAtomic(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << text;
    out.flush();
    if (!out) throw InputError("cannot write " + tmp.string());
  }
  SyncPath(tmp, false);
  fs::rename(tmp, path);
  SyncPath(path.has_parent_path() ? path.parent_path() : fs::path("."), true);
}

void ReplaceDirectory(const fs::path& dir, const std::function<void(const std::string& tmp)>& write) {
  const fs::path tmp = dir.string() + ".tmp";
  fs::remove_all(tmp);
  write(tmp.string());
  for (const auto& e : fs::directory_iterator(tmp))
    if (e.is_regular_file()) SyncPath(e.path(), false);
  SyncPath(tmp, true);
  fs::remove_all(dir);
  fs::rename(tmp, dir);
  SyncPath(dir.has_parent_path() ? dir.parent_path() : fs::path("."), true);
}

}  // namespace goat
