// File helpers of the subcommands: those of game/files.h, and the JSON a helper tool prints.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "game/files.h"

namespace goat::cli {

using goat::ReadAll;
using goat::ReplaceDirectory;
using goat::WriteAtomic;
// Runs `command` (a shell line) and parses the one JSON object it prints; null when it fails, exits
// non-zero or prints anything else (used for the optional PyTorch comparisons).
nlohmann::json RunJsonTool(const std::string& command);

}  // namespace goat::cli
