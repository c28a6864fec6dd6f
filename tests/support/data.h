// Test helpers: the copied reference data (tests/data/) and JSON comparison.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace goat::testing {

std::string DataPath(const std::string& relative);
// Reads a gzip (or plain) JSON-lines file.
std::vector<nlohmann::json> ReadJsonLines(const std::string& path);
// A gtest-friendly name for a data file: its base name up to the first dot, [A-Za-z0-9_] only.
std::string FileTestName(const std::string& path);
std::vector<std::string> ListFiles(const std::string& dir, const std::string& suffix);
// The first difference between two JSON values as "path: got X, want Y", or "" if equal.
// Numbers compare by value (20 == 20.0); key order is ignored, list order is not.
std::string JsonDiff(const nlohmann::json& got, const nlohmann::json& want,
                     const std::string& path = "");

}  // namespace goat::testing
