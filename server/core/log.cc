#include "server/core/log.h"

#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>

namespace goat::server::log {
namespace {

std::mutex g_mu;
std::shared_ptr<spdlog::logger> g_logger;
bool g_json = false;

spdlog::level::level_enum ToSpd(Level l) {
  switch (l) {
    case Level::kDebug: return spdlog::level::debug;
    case Level::kInfo: return spdlog::level::info;
    case Level::kWarn: return spdlog::level::warn;
    case Level::kError: return spdlog::level::err;
    case Level::kOff: return spdlog::level::off;
  }
  return spdlog::level::info;
}

std::shared_ptr<spdlog::logger> Logger() {
  std::lock_guard<std::mutex> lock(g_mu);
  if (!g_logger) {
    g_logger = std::make_shared<spdlog::logger>("goat", std::make_shared<spdlog::sinks::stderr_sink_mt>());
    g_logger->set_pattern("%Y-%m-%dT%H:%M:%S.%eZ %-5l %v", spdlog::pattern_time_type::utc);
    g_logger->set_level(spdlog::level::info);
  }
  return g_logger;
}

// A text value: bare when it is a plain word, else JSON-quoted (so spaces and quotes stay readable).
std::string TextValue(const nlohmann::json& v) {
  if (!v.is_string()) return v.dump();
  const std::string& s = v.get_ref<const std::string&>();
  bool plain = !s.empty();
  for (char c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.' ||
          c == ':' || c == '/'))
      plain = false;
  return plain ? s : v.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

}  // namespace

void Configure(const std::string& level, const std::string& format, std::ostream* sink) {
  Level l;
  if (level == "debug") l = Level::kDebug;
  else if (level == "info") l = Level::kInfo;
  else if (level == "warn") l = Level::kWarn;
  else if (level == "error") l = Level::kError;
  else if (level == "off") l = Level::kOff;
  else throw std::invalid_argument("log level must be debug, info, warn, error or off");
  if (format != "text" && format != "json") throw std::invalid_argument("log format must be text or json");
  std::shared_ptr<spdlog::sinks::sink> s;
  if (sink) {
    s = std::make_shared<spdlog::sinks::ostream_sink_mt>(*sink, /*force_flush=*/true);
  } else {
    s = std::make_shared<spdlog::sinks::stderr_sink_mt>();
  }
  auto logger = std::make_shared<spdlog::logger>("goat", s);
  if (format == "json") {
    logger->set_pattern("{\"ts\":\"%Y-%m-%dT%H:%M:%S.%fZ\",\"level\":\"%l\",%v}", spdlog::pattern_time_type::utc);
  } else {
    logger->set_pattern("%Y-%m-%dT%H:%M:%S.%eZ %-5l %v", spdlog::pattern_time_type::utc);
  }
  logger->set_level(ToSpd(l));
  logger->flush_on(spdlog::level::warn);
  std::lock_guard<std::mutex> lock(g_mu);
  g_logger = logger;
  g_json = format == "json";
}

bool Enabled(Level level) { return Logger()->should_log(ToSpd(level)); }

void Event(Level level, std::string_view event, const Fields& fields) {
  auto logger = Logger();
  if (!logger->should_log(ToSpd(level))) return;
  bool json;
  {
    std::lock_guard<std::mutex> lock(g_mu);
    json = g_json;
  }
  std::string line;
  if (json) {
    line = "\"event\":" + nlohmann::json(std::string(event)).dump();
    for (const auto& [k, v] : fields)
      line += "," + nlohmann::json(k).dump() + ":" +
              v.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  } else {
    line = std::string(event);
    for (const auto& [k, v] : fields) line += " " + k + "=" + TextValue(v);
  }
  logger->log(ToSpd(level), "{}", line);
}

void Limited(Level level, std::string_view event, std::string_view key, Fields fields, double per_second) {
  if (!Enabled(level)) return;
  struct Bucket {
    double tokens;
    std::chrono::steady_clock::time_point last;
    uint64_t suppressed = 0;
  };
  static std::mutex mu;
  static std::map<std::string, Bucket> buckets;
  const auto now = std::chrono::steady_clock::now();
  uint64_t suppressed = 0;
  {
    std::lock_guard<std::mutex> lock(mu);
    if (buckets.size() > 10000) buckets.clear();  // bounded whatever the number of addresses
    std::string k(event);
    k += '|';
    k += key;
    auto [it, fresh] = buckets.try_emplace(k, Bucket{per_second, now, 0});
    Bucket& b = it->second;
    if (!fresh)
      b.tokens = std::min(per_second, b.tokens + per_second * std::chrono::duration<double>(now - b.last).count());
    b.last = now;
    if (b.tokens < 1) {
      ++b.suppressed;
      return;
    }
    b.tokens -= 1;
    suppressed = b.suppressed;
    b.suppressed = 0;
  }
  if (suppressed) fields.emplace_back("suppressed", suppressed);
  Event(level, event, fields);
}

}  // namespace goat::server::log
