#include "server/core/protocol.h"

#include <cmath>
#include <nlohmann/json.hpp>

namespace goat::server {
namespace {

using nlohmann::json;

struct Invalid {
  ErrorCode code;
  std::string message;
};

// Nesting depth of a JSON text (brackets outside strings); stops counting past `limit`.
int JsonDepth(std::string_view s, int limit) {
  int depth = 0, max_depth = 0;
  bool in_string = false, escaped = false;
  for (char c : s) {
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    if (c == '"') {
      in_string = true;
    } else if (c == '{' || c == '[') {
      max_depth = std::max(max_depth, ++depth);
      if (max_depth > limit) return max_depth;
    } else if (c == '}' || c == ']') {
      --depth;
    }
  }
  return max_depth;
}

size_t Utf8Chars(const std::string& s) {
  size_t n = 0;
  for (unsigned char c : s) n += (c & 0xC0) != 0x80;
  return n;
}

// Every string (keys included) at most kMaxStringChars characters.
void CheckStrings(const json& v, const std::string& path) {
  if (v.is_string()) {
    if (Utf8Chars(v.get_ref<const std::string&>()) > kMaxStringChars)
      throw Invalid{ErrorCode::kBadMessage, "field '" + path + "': string longer than 128 characters"};
  } else if (v.is_object()) {
    for (const auto& [k, item] : v.items()) {
      if (Utf8Chars(k) > kMaxStringChars)
        throw Invalid{ErrorCode::kBadMessage, "a field name is longer than 128 characters"};
      CheckStrings(item, path.empty() ? k : path + "." + k);
    }
  } else if (v.is_array()) {
    for (size_t i = 0; i < v.size(); ++i) CheckStrings(v[i], path + "[" + std::to_string(i) + "]");
  }
}

[[noreturn]] void Bad(const std::string& field, const std::string& what) {
  throw Invalid{ErrorCode::kBadMessage, "field '" + field + "': " + what};
}

class Fields {
 public:
  Fields(const json& obj, std::initializer_list<const char*> allowed) : obj_(obj) {
    for (const auto& [k, v] : obj.items()) {
      (void)v;
      bool ok = k == "type" || k == "id";
      for (const char* a : allowed) ok = ok || k == a;
      if (!ok) Bad(k, "unknown field for this message type");
    }
  }
  const json* Get(const char* key) const {
    auto it = obj_.find(key);
    return it == obj_.end() ? nullptr : &*it;
  }
  std::optional<int64_t> Int(const char* key, int64_t lo, int64_t hi) const {
    const json* v = Get(key);
    if (!v) return std::nullopt;
    if (!v->is_number_integer() && !v->is_number_unsigned()) {
      // Accept integral floats such as 150.0 (JavaScript numbers), nothing else.
      if (v->is_number_float()) {
        double d = v->get<double>();
        if (std::isfinite(d) && d == std::floor(d) && d >= static_cast<double>(lo) &&
            d <= static_cast<double>(hi))
          return static_cast<int64_t>(d);
      }
      Bad(key, "must be an integer from " + std::to_string(lo) + " to " + std::to_string(hi));
    }
    if (v->is_number_unsigned() && v->get<uint64_t>() > static_cast<uint64_t>(hi))
      Bad(key, "must be an integer from " + std::to_string(lo) + " to " + std::to_string(hi));
    int64_t x = v->get<int64_t>();
    if (x < lo || x > hi)
      Bad(key, "must be an integer from " + std::to_string(lo) + " to " + std::to_string(hi));
    return x;
  }
  int64_t RequiredInt(const char* key, int64_t lo, int64_t hi) const {
    auto x = Int(key, lo, hi);
    if (!x) Bad(key, "missing");
    return *x;
  }
  std::optional<bool> Bool(const char* key) const {
    const json* v = Get(key);
    if (!v) return std::nullopt;
    if (!v->is_boolean()) Bad(key, "must be true or false");
    return v->get<bool>();
  }
  std::optional<double> Number(const char* key) const {
    const json* v = Get(key);
    if (!v) return std::nullopt;
    if (!v->is_number()) Bad(key, "must be a number");
    double d = v->get<double>();
    if (!std::isfinite(d)) Bad(key, "must be finite");
    return d;
  }
  std::optional<std::string> String(const char* key) const {
    const json* v = Get(key);
    if (!v) return std::nullopt;
    if (!v->is_string()) Bad(key, "must be a string");
    return v->get<std::string>();
  }
  std::string RequiredString(const char* key) const {
    auto s = String(key);
    if (!s) Bad(key, "missing");
    return *s;
  }
  std::string OneOf(const char* key, std::initializer_list<const char*> values, bool required,
                    const char* fallback) const {
    auto s = String(key);
    if (!s) {
      if (required) Bad(key, "missing");
      return fallback;
    }
    std::string list;
    for (const char* v : values) {
      if (*s == v) return *s;
      list += list.empty() ? "" : ", ";
      list += v;
    }
    Bad(key, "must be one of " + list);
  }

 private:
  const json& obj_;
};

constexpr int64_t kMaxId = 2147483647;
constexpr int64_t kMaxSeed = (int64_t{1} << 53);  // exact in a JavaScript number

SeatSpec ParseSeat(const json& v, const std::string& field) {
  if (!v.is_object()) Bad(field, "must be an object {\"kind\": \"me\"|\"agent\"|\"open\"}");
  SeatSpec seat;
  auto kind = v.find("kind");
  if (kind == v.end() || !kind->is_string()) Bad(field + ".kind", "missing or not a string");
  const std::string& k = kind->get_ref<const std::string&>();
  if (k == "me") {
    seat.kind = SeatKindSpec::kMe;
  } else if (k == "agent") {
    seat.kind = SeatKindSpec::kAgent;
  } else if (k == "open") {
    seat.kind = SeatKindSpec::kOpen;
  } else {
    Bad(field + ".kind", "must be one of me, agent, open");
  }
  for (const auto& [key, item] : v.items()) {
    if (key == "kind") continue;
    if (key == "agent" && seat.kind == SeatKindSpec::kAgent) {
      if (!item.is_string() || item.get_ref<const std::string&>().empty())
        Bad(field + ".agent", "must be a non-empty string");
      seat.agent = item.get<std::string>();
      continue;
    }
    Bad(field + "." + key, "unknown field for a seat of kind " + k);
  }
  if (seat.kind == SeatKindSpec::kAgent && seat.agent.empty()) Bad(field + ".agent", "missing");
  return seat;
}

ClientMessage Parse(const json& obj) {
  ClientMessage m;
  const std::string& type = obj.at("type").get_ref<const std::string&>();
  if (type == "hello") {
    Fields f(obj, {"protocol", "client", "role", "token"});
    m.type = MsgType::kHello;
    m.protocol = static_cast<int>(f.RequiredInt("protocol", 0, kMaxId));
    m.client = f.OneOf("client", {"browser", "bot", "admin"}, true, "");
    m.role = f.OneOf("role", {"player", "spectator"}, false, "player");
    m.token = f.String("token");
  } else if (type == "ready") {
    Fields f(obj, {});
    m.type = MsgType::kReady;
  } else if (type == "create") {
    Fields f(obj, {"layout", "seats", "horizon", "tick_ms", "sync", "old_dynamics", "seed",
                   "record", "detail"});
    m.type = MsgType::kCreate;
    m.layout = f.RequiredString("layout");
    const json* seats = f.Get("seats");
    if (!seats) Bad("seats", "missing");
    if (!seats->is_array() || seats->size() != 2) Bad("seats", "must be a list of two seat specs");
    for (size_t i = 0; i < 2; ++i) m.seats.push_back(ParseSeat((*seats)[i], "seats[" + std::to_string(i) + "]"));
    if (auto h = f.Int("horizon", 1, 100000)) m.horizon = static_cast<int>(*h);
    if (auto t = f.Int("tick_ms", 50, 2000)) m.tick_ms = static_cast<int>(*t);
    m.lockstep = f.OneOf("sync", {"realtime", "lockstep"}, false, "realtime") == "lockstep";
    m.old_dynamics = f.Bool("old_dynamics");
    if (auto s = f.Int("seed", 0, kMaxSeed)) m.seed = static_cast<uint64_t>(*s);
    m.record = f.Bool("record");
    m.detail = f.Bool("detail").value_or(false);
  } else if (type == "join") {
    Fields f(obj, {"game_id", "seat", "detail", "key"});
    m.type = MsgType::kJoin;
    m.game_id = f.RequiredString("game_id");
    if (f.Get("key")) m.key = f.RequiredString("key");
    if (auto s = f.Int("seat", 0, 1)) m.seat = static_cast<int>(*s);
    m.detail = f.Bool("detail").value_or(false);
  } else if (type == "action") {
    Fields f(obj, {"action", "t", "repeat", "client_ms"});
    m.type = MsgType::kAction;
    const json* a = f.Get("action");
    if (!a) Bad("action", "missing");
    if (a->is_string()) {
      m.action = ActionFromName(a->get_ref<const std::string&>());
      if (m.action < 0) Bad("action", "must be 0..5 or one of UP, DOWN, RIGHT, LEFT, STAY, SPACE");
    } else {
      m.action = static_cast<int>(f.RequiredInt("action", 0, 5));
    }
    m.t = f.Int("t", 0, kMaxId);
    m.repeat = f.Bool("repeat").value_or(false);
    m.client_ms = f.Number("client_ms");
  } else if (type == "leave") {
    Fields f(obj, {});
    m.type = MsgType::kLeave;
  } else if (type == "ping") {
    Fields f(obj, {"client_ms"});
    m.type = MsgType::kPing;
    m.client_ms = f.Number("client_ms");
    if (!m.client_ms) Bad("client_ms", "missing");
  } else if (type == "spectate") {
    Fields f(obj, {"game_id"});
    m.type = MsgType::kSpectate;
    m.game_id = f.RequiredString("game_id");
  } else if (type == "client_event") {
    Fields f(obj, {"kind", "client_ms", "detail"});
    m.type = MsgType::kClientEvent;
    m.event_kind = f.OneOf("kind", {"focus", "blur", "hidden", "visible", "resize"}, true, "");
    m.client_ms = f.Number("client_ms");
    if (const json* d = f.Get("detail")) m.event_detail = d->dump();
  } else {
    throw Invalid{ErrorCode::kUnknownType, "unknown message type '" + type + "'"};
  }
  return m;
}

}  // namespace

const char* ErrorCodeName(ErrorCode c) {
  switch (c) {
    case ErrorCode::kNotHello: return "not_hello";
    case ErrorCode::kProtocolMismatch: return "protocol_mismatch";
    case ErrorCode::kBadJson: return "bad_json";
    case ErrorCode::kBadMessage: return "bad_message";
    case ErrorCode::kUnknownType: return "unknown_type";
    case ErrorCode::kUnauthorized: return "unauthorized";
    case ErrorCode::kNotAllowed: return "not_allowed";
    case ErrorCode::kNoSuchGame: return "no_such_game";
    case ErrorCode::kGameFull: return "game_full";
    case ErrorCode::kNotInGame: return "not_in_game";
    case ErrorCode::kBadLayout: return "bad_layout";
    case ErrorCode::kBadAgent: return "bad_agent";
    case ErrorCode::kCapacity: return "capacity";
    case ErrorCode::kRateLimited: return "rate_limited";
    case ErrorCode::kInternal: return "internal";
  }
  return "internal";
}

int ActionFromName(std::string_view name) {
  static constexpr const char* kNames[] = {"UP", "DOWN", "RIGHT", "LEFT", "STAY", "SPACE"};
  for (int i = 0; i < 6; ++i)
    if (name == kNames[i]) return i;
  return -1;
}

const char* ActionName(int code) {
  static constexpr const char* kNames[] = {"UP", "DOWN", "RIGHT", "LEFT", "STAY", "SPACE"};
  return code >= 0 && code < 6 ? kNames[code] : "?";
}

ParseResult ParseClientMessage(std::string_view frame) {
  ParseResult r;
  if (frame.size() > kMaxClientFrameBytes) {
    r.error = ProtocolError{ErrorCode::kBadMessage, "frame larger than 4096 bytes", std::nullopt};
    return r;
  }
  if (JsonDepth(frame, kMaxJsonDepth) > kMaxJsonDepth) {
    r.error = ProtocolError{ErrorCode::kBadJson, "JSON nested deeper than 8 levels", std::nullopt};
    return r;
  }
  json obj = json::parse(frame, nullptr, /*allow_exceptions=*/false);
  if (obj.is_discarded()) {
    r.error = ProtocolError{ErrorCode::kBadJson, "not valid JSON (or not valid UTF-8)", std::nullopt};
    return r;
  }
  std::optional<int64_t> ref;
  try {
    if (!obj.is_object()) throw Invalid{ErrorCode::kBadMessage, "a message must be a JSON object"};
    auto id = obj.find("id");
    if (id != obj.end()) {
      if (!id->is_number_integer() || id->get<int64_t>() < 0 || id->get<int64_t>() > kMaxId)
        Bad("id", "must be an integer from 0 to 2147483647");
      ref = id->get<int64_t>();
    }
    auto type = obj.find("type");
    if (type == obj.end()) Bad("type", "missing");
    if (!type->is_string()) Bad("type", "must be a string");
    CheckStrings(obj, "");
    r.message = Parse(obj);
    r.message->id = ref;
  } catch (const Invalid& e) {
    r.error = ProtocolError{e.code, e.message, ref};
  } catch (const json::exception& e) {
    r.error = ProtocolError{ErrorCode::kBadMessage, e.what(), ref};
  }
  return r;
}

std::string JsonString(std::string_view s) { return json(std::string(s)).dump(-1, ' ', false, json::error_handler_t::replace); }

std::string ErrorJson(const ProtocolError& e, bool fatal) {
  json j = {{"type", "error"}, {"code", ErrorCodeName(e.code)}, {"message", e.message}, {"fatal", fatal}};
  if (e.ref) j["ref"] = *e.ref;
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

}  // namespace goat::server
