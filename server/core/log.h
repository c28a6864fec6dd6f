// The server's log (spdlog): one line per event, `event key=value ...` as text or one JSON object
// per line (`log_format: json`) for log collectors. Events name what happened (connection_open,
// game_start, refused, ...), never a participant's data or a secret. Thread-safe.
#pragma once

#include <nlohmann/json.hpp>
#include <ostream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace goat::server::log {

enum class Level { kDebug, kInfo, kWarn, kError, kOff };

using Fields = std::vector<std::pair<std::string, nlohmann::json>>;

// Sets the level ("debug".."off") and format ("text" | "json"); logs to stderr, or to `sink` when
// given (tests). Throws std::invalid_argument on an unknown level or format.
void Configure(const std::string& level, const std::string& format, std::ostream* sink = nullptr);
bool Enabled(Level level);
void Event(Level level, std::string_view event, const Fields& fields = {});

// At most `per_second` lines a second for this (event, key) — key is usually the client's
// address — so that an attacker cannot flood the log; the next line that passes carries
// "suppressed": the count left out since the last one.
void Limited(Level level, std::string_view event, std::string_view key, Fields fields, double per_second = 2);

inline void Debug(std::string_view e, const Fields& f = {}) { Event(Level::kDebug, e, f); }
inline void Info(std::string_view e, const Fields& f = {}) { Event(Level::kInfo, e, f); }
inline void Warn(std::string_view e, const Fields& f = {}) { Event(Level::kWarn, e, f); }
inline void Error(std::string_view e, const Fields& f = {}) { Event(Level::kError, e, f); }

}  // namespace goat::server::log
