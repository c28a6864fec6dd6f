// The WebSocket protocol (spec server-and-study §2): strict parsing of client messages and the
// server's messages. One JSON object per text frame; every limit of §2.1 is checked here, so the
// network layer only moves bytes.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace goat::server {

inline constexpr int kProtocolVersion = 1;
inline constexpr size_t kMaxClientFrameBytes = 4096;
inline constexpr int kMaxJsonDepth = 8;
inline constexpr size_t kMaxStringChars = 128;

// Close codes (§2.1).
enum CloseCode : uint16_t {
  kCloseNormal = 1000,
  kCloseGoingAway = 1001,
  kCloseBadPayload = 1007,  // invalid UTF-8 in a text frame
  kClosePolicy = 1008,
  kCloseTooBig = 1009,
  kCloseInternal = 1011,
  kCloseSuperseded = 4001,
  kCloseFinished = 4002,
  kCloseHeartbeat = 4003,
};

// Error codes (§2.4).
enum class ErrorCode {
  kNotHello,
  kProtocolMismatch,
  kBadJson,
  kBadMessage,
  kUnknownType,
  kUnauthorized,
  kNotAllowed,
  kNoSuchGame,
  kGameFull,
  kNotInGame,
  kBadLayout,
  kBadAgent,
  kCapacity,
  kRateLimited,
  kInternal,
};
const char* ErrorCodeName(ErrorCode c);

struct ProtocolError {
  ErrorCode code;
  std::string message;
  std::optional<int64_t> ref;  // the offending message's `id`, when it had a valid one
};

enum class MsgType { kHello, kReady, kCreate, kJoin, kAction, kLeave, kPing, kSpectate, kClientEvent };

enum class SeatKindSpec { kMe, kAgent, kOpen };
struct SeatSpec {
  SeatKindSpec kind = SeatKindSpec::kOpen;
  std::string agent;  // registry name, kind == kAgent only
};

struct ClientMessage {
  MsgType type = MsgType::kHello;
  std::optional<int64_t> id;
  // hello
  int protocol = 0;
  std::string client;  // browser | bot | admin
  std::string role = "player";
  std::optional<std::string> token;
  // create
  std::string layout;
  std::vector<SeatSpec> seats;
  std::optional<int> horizon;
  std::optional<int> tick_ms;
  bool lockstep = false;
  std::optional<bool> old_dynamics;
  std::optional<uint64_t> seed;
  std::optional<bool> record;
  bool detail = false;
  // join, spectate
  std::string game_id;
  std::optional<int> seat;
  std::string key;  // join: the seat's key, for seats a server-side plan reserved ("": none)
  // action
  int action = 4;
  std::optional<int64_t> t;
  bool repeat = false;
  std::optional<double> client_ms;  // action, ping, client_event
  // client_event
  std::string event_kind;
  std::string event_detail;  // the `detail` value re-serialised, "" if absent
};

// Parses one text frame. Returns the message or the error to answer with (bad_json,
// bad_message naming the field, unknown_type).
struct ParseResult {
  std::optional<ClientMessage> message;
  std::optional<ProtocolError> error;
};
ParseResult ParseClientMessage(std::string_view frame);

// An action value of the protocol: code 0..5 or UP/DOWN/RIGHT/LEFT/STAY/SPACE; -1 if invalid.
int ActionFromName(std::string_view name);
const char* ActionName(int code);

// JSON helpers for the server's messages.
std::string ErrorJson(const ProtocolError& e, bool fatal);
std::string JsonString(std::string_view s);  // a quoted, escaped JSON string

}  // namespace goat::server
