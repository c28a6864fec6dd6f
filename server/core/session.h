// One client connection's protocol logic (spec §2): hello, create/join/leave, actions, pings,
// rate limits and the error policy. The network layer feeds it frames and closes; everything it
// says goes through the Connection, so it is unit-testable without sockets. Calls for one
// session are serialised by the caller (the connection's strand).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "server/core/lobby.h"

namespace goat::server {

class Connection : public Viewer {
 public:
  // Sends a close frame with `code` after the queued messages; further Sends are dropped.
  virtual void Close(uint16_t code, const std::string& reason) = 0;
  void Superseded() override { Close(kCloseSuperseded, "another connection took this seat over"); }
};

class Session {
 public:
  // `conn_id`: the random id the client is told (and its player id is built from); `address`:
  // the client's address (its game budget).
  Session(Lobby& lobby, std::weak_ptr<Connection> connection, std::string conn_id,
          std::string address);
  ~Session();
  void OnText(std::string_view frame);
  void OnBinary();
  // A frame larger than the protocol allows: error, then close 1009.
  void OnTooBig();
  // A text message that is not valid UTF-8: error, then close 1007.
  void OnInvalidUtf8();
  // No hello arrived in time: error, then close 1008.
  void OnHelloTimeout();
  // The connection is gone (closed by either side or dead): leave any game.
  void OnClosed();
  bool closed() const { return closed_; }
  bool hello_received() const { return hello_; }
  // In no game, and no message for at least `limit` (WebSocket-level pings do not count).
  bool Idle(TimePoint now, std::chrono::seconds limit);
  const std::string& conn_id() const { return conn_id_; }

 private:
  void Error(ErrorCode code, const std::string& message, std::optional<int64_t> ref, bool fatal,
             uint16_t close_code = 0);
  void Countable(ErrorCode code, const std::string& message, std::optional<int64_t> ref);
  void Send(const std::string& text);
  void Handle(const ClientMessage& m);
  std::shared_ptr<LiveGame> CurrentGame();
  // free play (or a bot) and not already in a game; else answers with not_allowed.
  bool MayStartGame(const ClientMessage& m);
  bool RateOk(bool is_action);

  // Whether this connection holds a seat of its current game; set on the game's context (a join
  // is decided there), read here.
  struct Membership {
    std::atomic<int> state{0};  // 0 pending, 1 seated, 2 join failed
  };

  Lobby& lobby_;
  std::weak_ptr<Connection> connection_;
  std::string conn_id_;
  std::string address_;
  std::shared_ptr<Membership> membership_;
  bool hello_ = false;
  TimePoint last_message_{};
  bool closed_ = false;
  bool is_bot_ = false;
  bool is_admin_ = false;
  std::shared_ptr<LiveGame> game_;
  // Rate limits: token buckets refilled continuously (60 messages/s, 40 actions/s).
  double msg_tokens_ = 60, act_tokens_ = 40;
  TimePoint last_refill_{};
  TimePoint last_rate_error_{};
  // Countable errors (bad_json, bad_message, unknown_type): 5 per minute are forgiven.
  TimePoint error_window_start_{};
  int errors_in_window_ = 0;
};

}  // namespace goat::server
