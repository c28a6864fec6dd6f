#include "server/core/session.h"

#include <chrono>
#include <nlohmann/json.hpp>

#include "server/core/limits.h"
#include "server/core/log.h"

namespace goat::server {

namespace {
double WallMs() {
  return std::chrono::duration<double, std::milli>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}
}  // namespace

Session::Session(Lobby& lobby, std::weak_ptr<Connection> connection, std::string conn_id,
                 std::string address)
    : lobby_(lobby),
      connection_(std::move(connection)),
      conn_id_(std::move(conn_id)),
      address_(std::move(address)) {
  last_refill_ = lobby_.now();
  error_window_start_ = last_refill_;
  last_message_ = last_refill_;
}

Session::~Session() = default;

void Session::Send(const std::string& text) {
  if (auto c = connection_.lock()) c->Send(std::make_shared<const std::string>(text), true);
}

void Session::Error(ErrorCode code, const std::string& message, std::optional<int64_t> ref,
                    bool fatal, uint16_t close_code) {
  if (closed_) return;
  if (auto* m = lobby_.metrics()) m->protocol_errors.fetch_add(1, std::memory_order_relaxed);
  Send(ErrorJson(ProtocolError{code, message, ref}, fatal));
  if (fatal) {
    closed_ = true;
    const uint16_t how = code == ErrorCode::kInternal ? uint16_t{kCloseInternal} : uint16_t{kClosePolicy};
    if (auto c = connection_.lock()) c->Close(close_code ? close_code : how, ErrorCodeName(code));
    OnClosed();
  }
}

void Session::Countable(ErrorCode code, const std::string& message, std::optional<int64_t> ref) {
  const TimePoint now = lobby_.now();
  if (now - error_window_start_ > std::chrono::minutes(1)) {
    error_window_start_ = now;
    errors_in_window_ = 0;
  }
  ++errors_in_window_;
  Error(code, message, ref, errors_in_window_ > 5);
}

bool Session::RateOk(bool is_action) {
  const TimePoint now = lobby_.now();
  const double dt = std::chrono::duration<double>(now - last_refill_).count();
  last_refill_ = now;
  msg_tokens_ = std::min(60.0, msg_tokens_ + 60.0 * dt);
  act_tokens_ = std::min(40.0, act_tokens_ + 40.0 * dt);
  bool ok = msg_tokens_ >= 1 && (!is_action || act_tokens_ >= 1);
  if (ok) {
    msg_tokens_ -= 1;
    if (is_action) act_tokens_ -= 1;
    return true;
  }
  if (auto* m = lobby_.metrics()) m->rate_limited.fetch_add(1, std::memory_order_relaxed);
  if (now - last_rate_error_ >= std::chrono::seconds(1)) {
    last_rate_error_ = now;
    log::Limited(log::Level::kInfo, "rate_limited", address_, {{"address", address_}});
    Error(ErrorCode::kRateLimited, "too many messages; excess is dropped", std::nullopt, false);
  }
  return false;
}

std::shared_ptr<LiveGame> Session::CurrentGame() {
  // A game is left behind once its game_over went out (it may wait for the replay's fsync), so
  // a client never sees a new game_start before the old game_over.
  if (game_ && ((game_->over && game_->delivered) || (membership_ && membership_->state.load() == 2))) {
    game_.reset();
    membership_.reset();
  }
  return game_;
}

void Session::OnTooBig() {
  Error(ErrorCode::kBadMessage,
        "frame larger than " + std::to_string(kMaxClientFrameBytes) + " bytes", std::nullopt, true,
        kCloseTooBig);
}

void Session::OnInvalidUtf8() {
  Error(ErrorCode::kBadMessage, "the text frame is not valid UTF-8", std::nullopt, true, kCloseBadPayload);
}

void Session::OnHelloTimeout() {
  if (hello_ || closed_) return;
  if (auto* m = lobby_.metrics()) m->hello_timeouts.fetch_add(1, std::memory_order_relaxed);
  log::Limited(log::Level::kInfo, "hello_timeout", address_, {{"address", address_}});
  Error(ErrorCode::kNotHello, "no hello within " + std::to_string(lobby_.config().hello_timeout_ms) + " ms",
        std::nullopt, true);
}

void Session::OnBinary() {
  Error(ErrorCode::kBadMessage, "binary frames are not accepted; send JSON text frames",
        std::nullopt, true);
}

bool Session::Idle(TimePoint now, std::chrono::seconds limit) {
  return !closed_ && !CurrentGame() && now - last_message_ >= limit;
}

void Session::OnText(std::string_view frame) {
  if (closed_) return;
  last_message_ = lobby_.now();
  if (frame.size() > kMaxClientFrameBytes) {
    OnTooBig();
    return;
  }
  ParseResult r = ParseClientMessage(frame);
  // Lockstep actions of a seated player are paced by the server, not rate-limited (§2.1); anyone
  // else's are.
  auto live = CurrentGame();
  const bool lockstep = live && live->game->config().lockstep && membership_ &&
                        membership_->state.load() == 1;
  const bool is_action = r.message && r.message->type == MsgType::kAction;
  if (!(lockstep && is_action) && !RateOk(is_action && !lockstep)) return;
  if (r.error) {
    if (!hello_) {
      Error(ErrorCode::kNotHello, "the first message must be a valid hello: " + r.error->message,
            r.error->ref, true);
      return;
    }
    Countable(r.error->code, r.error->message, r.error->ref);
    return;
  }
  try {
    Handle(*r.message);
  } catch (const std::exception& e) {
    Error(ErrorCode::kInternal, "internal error", r.message->id, true);
  }
}

bool Session::MayStartGame(const ClientMessage& m) {
  if (!lobby_.config().free_play) {
    Error(ErrorCode::kNotAllowed, "free play is not enabled on this server", m.id, false);
    return false;
  }
  if (CurrentGame()) {
    Error(ErrorCode::kNotAllowed, "this connection is already in a game; leave it first", m.id,
          false);
    return false;
  }
  return true;
}

void Session::Handle(const ClientMessage& m) {
  const auto& cfg = lobby_.config();
  if (!hello_) {
    if (m.type != MsgType::kHello) {
      Error(ErrorCode::kNotHello, "the first message must be hello", m.id, true);
      return;
    }
    if (m.protocol != kProtocolVersion) {
      Error(ErrorCode::kProtocolMismatch,
            "protocol " + std::to_string(m.protocol) + " is not supported (this server speaks 1)",
            m.id, true);
      return;
    }
    if (m.client == "bot") {
      if (!cfg.bots) {
        Error(ErrorCode::kNotAllowed, "bots are not enabled on this server", m.id, true);
        return;
      }
      if (cfg.bot_token.empty() || !ConstantTimeEqual(m.token.value_or(""), cfg.bot_token)) {
        if (auto* mt = lobby_.metrics()) mt->refused_auth.fetch_add(1, std::memory_order_relaxed);
        log::Limited(log::Level::kWarn, "refused", address_, {{"what", "bot"}, {"why", "bad token"}, {"address", address_}});
        Error(ErrorCode::kUnauthorized,
              "a valid bot token is required (the server's bot_token; `goat serve` writes it to "
              "its bot_token_file)",
              m.id, true);
        return;
      }
      is_bot_ = true;
    } else if (m.client == "admin") {
      // The same guard as the HTTP admin routes: wrong tokens count against the address.
      const AdminGuard::Result auth = lobby_.admin_guard().Check(m.token.value_or(""), address_, BudgetClock::now());
      if (auth != AdminGuard::Result::kOk) {
        if (auto* mt = lobby_.metrics()) mt->refused_auth.fetch_add(1, std::memory_order_relaxed);
        if (auth == AdminGuard::Result::kLocked) {
          Error(ErrorCode::kUnauthorized, "too many wrong admin tokens from this address; wait a minute", m.id, true);
          return;
        }
        log::Limited(log::Level::kWarn, "refused", address_, {{"what", "admin"}, {"why", "bad token"}, {"address", address_}});
        Error(ErrorCode::kUnauthorized, "a valid admin token is required", m.id, true);
        return;
      }
      is_admin_ = true;
    }
    hello_ = true;
    nlohmann::json w = {{"type", "welcome"},      {"protocol", kProtocolVersion},
                        {"conn_id", conn_id_},    {"server_ms", WallMs()},
                        {"mode", "freeplay"}};
    Send(w.dump());
    return;
  }
  auto conn = connection_.lock();
  if (!conn) return;
  switch (m.type) {
    case MsgType::kHello:
      Countable(ErrorCode::kBadMessage, "hello was already received", m.id);
      return;
    case MsgType::kReady:
      return;  // study rounds only; nothing to do in free play
    case MsgType::kCreate: {
      if (!MayStartGame(m)) return;
      auto created = lobby_.Create(m, conn, is_bot_, (is_bot_ ? "bot:" : "player:") + conn_id_, address_);
      if (created.error) {
        Error(created.error->code, created.error->message, m.id, false);
        return;
      }
      game_ = created.live;
      membership_ = std::make_shared<Membership>();
      {
        bool seated = false;
        for (const auto& seat : m.seats) seated |= seat.kind == SeatKindSpec::kMe;
        membership_->state = seated ? 1 : 0;
      }
      const std::string id = game_->id;
      lobby_.Run(game_, [lb = &lobby_, conn, id](Game& g) {
        if (g.waiting_for_players()) {
          conn->Send(std::make_shared<const std::string>(
                         "{\"type\":\"waiting\",\"reason\":\"partner\",\"game_id\":" +
                         JsonString(id) + "}"),
                     true);
        } else {
          g.Start(lb->now());
        }
      });
      return;
    }
    case MsgType::kJoin: {
      // A keyed seat (reserved by a server-side plan, e.g. a study round) is authorised by its
      // key, free play or not; any other join is free play.
      if (m.key.empty() ? !MayStartGame(m) : CurrentGame() != nullptr) {
        if (!m.key.empty()) Error(ErrorCode::kNotAllowed, "this connection is already in a game; leave it first", m.id, false);
        return;
      }
      auto live = lobby_.Find(m.game_id);
      if (!live) {
        Error(ErrorCode::kNoSuchGame, "no game '" + m.game_id + "'", m.id, false);
        return;
      }
      if (live->game->config().lockstep && !is_bot_) {
        Error(ErrorCode::kNotAllowed, "lockstep games are for bots only", m.id, false);
        return;
      }
      game_ = live;
      membership_ = std::make_shared<Membership>();
      const bool bot = is_bot_;
      const auto seat = m.seat;
      const bool detail = m.detail;
      const auto ref = m.id;
      const std::string pid = (bot ? "bot:" : "player:") + conn_id_;
      lobby_.Run(live, [lb = &lobby_, conn, seat, detail, bot, ref, pid, key = m.key, member = membership_](Game& g) {
        if (g.Join(conn, seat, detail, bot ? SeatKind::kBot : SeatKind::kHuman, pid, key) < 0) {
          member->state = 2;  // the connection is free to create or join again
          conn->Send(std::make_shared<const std::string>(
                         ErrorJson({ErrorCode::kGameFull, "no open seat in this game", ref}, false)),
                     true);
          return;
        }
        member->state = 1;
        if (!g.waiting_for_players()) g.Start(lb->now());
      });
      return;
    }
    case MsgType::kAction: {
      auto live = CurrentGame();
      if (!live) {
        Error(ErrorCode::kNotInGame, "not in a game", m.id, false);
        return;
      }
      const int action = m.action;
      const bool repeat = m.repeat;
      const auto t = m.t;
      const auto ref = m.id;
      Connection* self = conn.get();
      lobby_.Run(live, [lb = &lobby_, conn, self, action, repeat, t, ref](Game& g) {
        ActionOutcome o = g.OnAction(self, action, repeat, t, lb->now());
        if (o == ActionOutcome::kDuplicate) {
          conn->Send(std::make_shared<const std::string>(ErrorJson(
                         {ErrorCode::kBadMessage,
                          "field 't': a second action for timestep " + std::to_string(g.timestep()),
                          ref},
                         false)),
                     true);
        } else if (o == ActionOutcome::kNotYourSeat) {
          conn->Send(std::make_shared<const std::string>(
                         ErrorJson({ErrorCode::kNotInGame, "you hold no seat in this game", ref}, false)),
                     true);
        }
      });
      return;
    }
    case MsgType::kLeave: {
      auto live = CurrentGame();
      if (!live) {
        Error(ErrorCode::kNotInGame, "not in a game", m.id, false);
        return;
      }
      Connection* self = conn.get();
      lobby_.Run(live, [self](Game& g) { g.RemoveViewer(self, true); });
      game_.reset();
      membership_.reset();
      return;
    }
    case MsgType::kPing: {
      nlohmann::json p = {{"type", "pong"}, {"client_ms", *m.client_ms}, {"server_ms", WallMs()}};
      Send(p.dump());
      return;
    }
    case MsgType::kSpectate: {
      if (!is_admin_) {
        Error(ErrorCode::kUnauthorized, "spectating needs the admin token", m.id, false);
        return;
      }
      auto live = lobby_.Find(m.game_id);
      if (!live) {
        Error(ErrorCode::kNoSuchGame, "no game '" + m.game_id + "'", m.id, false);
        return;
      }
      if (CurrentGame()) {
        Error(ErrorCode::kNotAllowed, "this connection is already in a game", m.id, false);
        return;
      }
      game_ = live;
      membership_ = std::make_shared<Membership>();  // no seat: its actions are rate-limited
      lobby_.Run(live, [lb = &lobby_, conn](Game& g) { g.AddSpectator(conn); });
      return;
    }
    case MsgType::kClientEvent: {
      // Handed to the game's recorder (a study trial keeps them; replays do not).
      auto live = CurrentGame();
      if (!live) return;
      Connection* self = conn.get();
      lobby_.Run(live, [self, conn, kind = m.event_kind, detail = m.event_detail](Game& g) {
        g.OnClientEvent(self, kind, detail);
      });
      return;
    }
  }
}

void Session::OnClosed() {
  closed_ = true;
  auto live = CurrentGame();
  game_.reset();
  if (!live) return;
  // The Viewer pointer identifies this connection inside the game; it may be gone already.
  auto conn = connection_.lock();
  const Viewer* self = conn.get();
  if (!self) return;
  lobby_.Run(live, [lb = &lobby_, self, conn](Game& g) { g.RemoveViewer(self, false, lb->now()); });
}

}  // namespace goat::server
