// File helpers the subcommands share: whole-file reads, writes that never leave a half-written
// file (temporary + rename), directories replaced the same way, and the JSON a helper tool prints.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

namespace goat::cli {

// The whole file ("" when it cannot be opened).
std::string ReadAll(const std::string& path);
// Writes `text` to path.tmp, then renames it over `path`; InputError when it cannot be written.
void WriteAtomic(const std::filesystem::path& path, const std::string& text);
// write(dir.tmp) fills a fresh temporary directory, which then replaces `dir`.
void ReplaceDirectory(const std::filesystem::path& dir, const std::function<void(const std::string& tmp)>& write);
// Runs `command` (a shell line) and parses the one JSON object it prints; null when it fails, exits
// non-zero or prints anything else (used for the optional PyTorch comparisons).
nlohmann::json RunJsonTool(const std::string& command);

}  // namespace goat::cli
