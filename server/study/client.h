// A simulated study participant: the browser's side of the study protocol over loopback HTTP and
// WebSocket (cookies, CSRF header, the stage pages, rounds played through /ws with a key), for
// the tests and the load benchmark. Everything it receives is kept, so tests can scan what a
// participant saw.
#pragma once

#include <chrono>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/study/config.h"

namespace goat::server::study {

struct HttpResult {
  int status = 0;
  std::map<std::string, std::string> headers;  // lower-case names; Set-Cookie values joined by '\n'
  std::string body;
};
// One HTTP/1.1 request on its own connection (Connection: close); throws InputError if the
// server cannot be reached or answers garbage.
HttpResult HttpCall(const std::string& host, int port, const std::string& method, const std::string& target,
                    const std::map<std::string, std::string>& headers = {}, const std::string& body = "",
                    std::chrono::milliseconds timeout = std::chrono::seconds(10));

class SimParticipant {
 public:
  SimParticipant(std::string host, int port, std::string study_id);
  // GET /study/ID?QUERY: keeps the cookies; returns the response.
  HttpResult Enter(const std::string& query = "");
  nlohmann::json Get();                  // GET /api/participant (throws unless 200)
  HttpResult GetRaw(const std::string& path);
  HttpResult Post(const std::string& path, const nlohmann::json& body, bool with_csrf = true);
  struct Round {
    int last_timestep = 0;  // of the last state received
    double score = 0;
    std::string end_reason;
    int states = 0;
    bool dropped = false;  // the connection was dropped on purpose (drop_after)
  };
  // Plays the current round: POST /api/participant/round, join over /ws with the key, send an
  // action from `policy` after each state, until game_over (or, with drop_after, abort the
  // connection after that many states).
  Round PlayRound(std::function<int(const nlohmann::json& state, int seat)> policy,
                  std::optional<int> drop_after = std::nullopt,
                  std::chrono::milliseconds timeout = std::chrono::seconds(120));
  // Answers the current question page validly (the quiz correctly, attention items as asked).
  HttpResult AnswerPage(const StudyConfig& c, const nlohmann::json& stage);
  // Goes from wherever the participant is to the end, playing every round with `policy`.
  nlohmann::json RunToEnd(const StudyConfig& c, std::function<int(const nlohmann::json&, int)> policy);

  const std::vector<std::string>& received() const { return received_; }
  const std::string& cookie() const { return cookie_; }
  void set_cookie(std::string c) { cookie_ = std::move(c); }
  const std::string& csrf() const { return csrf_; }

 private:
  std::map<std::string, std::string> Headers(bool with_csrf) const;
  void KeepCookies(const HttpResult& r);
  std::string host_;
  int port_;
  std::string study_;
  std::string cookie_, csrf_;
  std::vector<std::string> received_;
};

}  // namespace goat::server::study
