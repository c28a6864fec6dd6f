#include "cli/files.h"

#include <cstdio>

namespace goat::cli {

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
