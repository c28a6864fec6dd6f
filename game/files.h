// File helpers shared by the components that write run state: whole-file reads, writes that never
// leave a half-written file (temporary + fsync + rename), and directories replaced the same way.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

namespace goat {

// The whole file ("" when it cannot be opened).
std::string ReadAll(const std::string& path);
// Writes `text` to path.tmp, flushes it to disk, then renames it over `path`; InputError when it
// cannot be written.
void WriteAtomic(const std::filesystem::path& path, const std::string& text);
// write(dir.tmp) fills a fresh temporary directory, which then replaces `dir`.
void ReplaceDirectory(const std::filesystem::path& dir, const std::function<void(const std::string& tmp)>& write);

}  // namespace goat
