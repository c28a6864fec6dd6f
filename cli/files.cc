#include "cli/files.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include "game/check.h"

namespace goat::cli {

namespace fs = std::filesystem;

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
  fs::rename(tmp, path);
}

void ReplaceDirectory(const fs::path& dir, const std::function<void(const std::string& tmp)>& write) {
  const fs::path tmp = dir.string() + ".tmp";
  fs::remove_all(tmp);
  write(tmp.string());
  fs::remove_all(dir);
  fs::rename(tmp, dir);
}

nlohmann::json RunJsonTool(const std::string& command) {
  FILE* p = popen(command.c_str(), "r");
  if (!p) return nullptr;
  std::string out;
  char buf[4096];
  while (fgets(buf, sizeof buf, p)) out += buf;
  const int rc = pclose(p);
  nlohmann::json j = nlohmann::json::parse(out, nullptr, false);
  return rc == 0 && j.is_object() ? j : nlohmann::json(nullptr);
}

}  // namespace goat::cli
