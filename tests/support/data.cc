#include "tests/support/data.h"

#include <zlib.h>

#include <algorithm>
#include <filesystem>
#include <stdexcept>

namespace goat::testing {

std::string DataPath(const std::string& relative) {
  return std::string(GOAT_TEST_DATA_DIR) + "/" + relative;
}

std::vector<nlohmann::json> ReadJsonLines(const std::string& path) {
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw std::runtime_error("cannot open " + path);
  std::string text;
  char buf[1 << 16];
  int n;
  while ((n = gzread(f, buf, sizeof buf)) > 0) text.append(buf, n);
  gzclose(f);
  std::vector<nlohmann::json> out;
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    if (end > start) out.push_back(nlohmann::json::parse(text.begin() + start, text.begin() + end));
    start = end + 1;
  }
  return out;
}

std::string FileTestName(const std::string& path) {
  std::string s = std::filesystem::path(path).filename().string();
  s = s.substr(0, s.find('.'));
  for (auto& c : s)
    if (!isalnum(static_cast<unsigned char>(c))) c = '_';
  return s;
}

std::vector<std::string> ListFiles(const std::string& dir, const std::string& suffix) {
  std::vector<std::string> out;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    std::string p = e.path().string();
    if (p.size() >= suffix.size() &&
        p.compare(p.size() - suffix.size(), suffix.size(), suffix) == 0)
      out.push_back(p);
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string JsonDiff(const nlohmann::json& got, const nlohmann::json& want,
                     const std::string& path) {
  auto show = [](const nlohmann::json& j) {
    std::string s = j.dump();
    return s.size() > 200 ? s.substr(0, 197) + "..." : s;
  };
  if (want.is_number() && got.is_number()) {
    if (got.get<double>() == want.get<double>()) return "";
    return path + ": got " + show(got) + ", want " + show(want);
  }
  if (got.type() != want.type()) return path + ": got " + show(got) + ", want " + show(want);
  if (want.is_object()) {
    for (auto it = want.begin(); it != want.end(); ++it) {
      if (!got.contains(it.key())) return path + "." + it.key() + ": missing";
      std::string d = JsonDiff(got[it.key()], it.value(), path + "." + it.key());
      if (!d.empty()) return d;
    }
    for (auto it = got.begin(); it != got.end(); ++it)
      if (!want.contains(it.key())) return path + "." + it.key() + ": unexpected key";
    return "";
  }
  if (want.is_array()) {
    if (got.size() != want.size())
      return path + ": " + std::to_string(got.size()) + " elements, want " +
             std::to_string(want.size()) + " (got " + show(got) + ", want " + show(want) + ")";
    for (size_t i = 0; i < want.size(); ++i) {
      std::string d = JsonDiff(got[i], want[i], path + "[" + std::to_string(i) + "]");
      if (!d.empty()) return d;
    }
    return "";
  }
  return got == want ? "" : path + ": got " + show(got) + ", want " + show(want);
}

}  // namespace goat::testing
