#include "server/study/client.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>

#include "game/check.h"
#include "server/core/http.h"
#include "server/net/client.h"

namespace goat::server::study {

using nlohmann::json;

HttpResult HttpCall(const std::string& host, int port, const std::string& method, const std::string& target,
                    const std::map<std::string, std::string>& headers, const std::string& body,
                    std::chrono::milliseconds timeout) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw InputError(std::string("socket: ") + std::strerror(errno));
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  if (inet_pton(AF_INET, host.c_str(), &a.sin_addr) != 1) {
    ::close(fd);
    throw InputError("bad host " + host);
  }
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    throw InputError("cannot connect to " + host + ":" + std::to_string(port));
  }
  std::string req = method + " " + target + " HTTP/1.1\r\nHost: " + host + ":" + std::to_string(port) +
                    "\r\nConnection: close\r\n";
  for (const auto& [k, v] : headers) req += k + ": " + v + "\r\n";
  if (method == "POST") req += "Content-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) + "\r\n";
  req += "\r\n" + body;
  for (size_t off = 0; off < req.size();) {
    const ssize_t n = ::send(fd, req.data() + off, req.size() - off, MSG_NOSIGNAL);
    if (n <= 0) {
      ::close(fd);
      throw InputError("send failed");
    }
    off += static_cast<size_t>(n);
  }
  std::string in;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) break;
    char buf[8192];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    in.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  HttpResult r;
  const size_t end = in.find("\r\n\r\n");
  if (in.rfind("HTTP/1.1 ", 0) != 0 || end == std::string::npos) throw InputError("no HTTP response from " + target);
  r.status = std::stoi(in.substr(9, 3));
  size_t line = in.find("\r\n") + 2;
  while (line < end) {
    const size_t next = in.find("\r\n", line);
    const std::string h = in.substr(line, next - line);
    const size_t colon = h.find(':');
    if (colon != std::string::npos) {
      std::string name = h.substr(0, colon);
      for (char& ch : name) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      std::string value = h.substr(colon + 1);
      while (!value.empty() && value.front() == ' ') value.erase(0, 1);
      auto& slot = r.headers[name];
      slot += (slot.empty() ? "" : "\n") + value;
    }
    line = next + 2;
  }
  r.body = in.substr(end + 4);
  return r;
}

SimParticipant::SimParticipant(std::string host, int port, std::string study_id)
    : host_(std::move(host)), port_(port), study_(std::move(study_id)) {}

void SimParticipant::KeepCookies(const HttpResult& r) {
  auto it = r.headers.find("set-cookie");
  if (it == r.headers.end()) return;
  size_t i = 0;
  while (i < it->second.size()) {
    size_t j = it->second.find('\n', i);
    if (j == std::string::npos) j = it->second.size();
    const std::string c = it->second.substr(i, j - i);
    i = j + 1;
    const std::string pair = c.substr(0, c.find(';'));
    if (pair.rfind("goat_p=", 0) == 0) cookie_ = pair.substr(7);
    if (pair.rfind("goat_csrf=", 0) == 0) csrf_ = pair.substr(10);
  }
}

std::map<std::string, std::string> SimParticipant::Headers(bool with_csrf) const {
  std::map<std::string, std::string> h;
  std::string cookies;
  if (!cookie_.empty()) cookies += "goat_p=" + cookie_;
  if (!csrf_.empty()) cookies += (cookies.empty() ? "" : "; ") + std::string("goat_csrf=") + csrf_;
  if (!cookies.empty()) h["Cookie"] = cookies;
  if (with_csrf && !csrf_.empty()) h["X-CSRF-Token"] = csrf_;
  return h;
}

HttpResult SimParticipant::Enter(const std::string& query) {
  HttpResult r = HttpCall(host_, port_, "GET", "/study/" + study_ + (query.empty() ? "" : "?" + query), Headers(false));
  KeepCookies(r);
  received_.push_back(r.body);
  return r;
}

HttpResult SimParticipant::GetRaw(const std::string& path) {
  HttpResult r = HttpCall(host_, port_, "GET", path, Headers(false));
  received_.push_back(r.body);
  return r;
}

json SimParticipant::Get() {
  HttpResult r = GetRaw("/api/participant");
  if (r.status != 200) throw InputError("GET /api/participant: " + std::to_string(r.status) + " " + r.body);
  return json::parse(r.body);
}

HttpResult SimParticipant::Post(const std::string& path, const json& body, bool with_csrf) {
  HttpResult r = HttpCall(host_, port_, "POST", path, Headers(with_csrf), body.dump());
  received_.push_back(r.body);
  return r;
}

SimParticipant::Round SimParticipant::PlayRound(std::function<int(const json&, int)> policy, std::optional<int> drop_after,
                                                std::chrono::milliseconds timeout) {
  Round out;
  HttpResult r = Post("/api/participant/round", json::object());
  if (r.status != 200) throw InputError("POST /api/participant/round: " + std::to_string(r.status) + " " + r.body);
  const json ticket = json::parse(r.body);
  WsClient ws;
  ws.Connect("ws://" + host_ + ":" + std::to_string(port_) + "/ws", std::chrono::seconds(5),
             "http://" + host_ + ":" + std::to_string(port_));
  ws.SendText(R"({"type":"hello","protocol":1,"client":"browser","role":"player"})");
  bool joined = false;
  int seat = 0;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto frame = ws.Read(std::chrono::milliseconds(2000));
    if (!frame) {
      if (ws.closed()) break;
      continue;
    }
    received_.push_back(*frame);
    const json m = json::parse(*frame);
    const std::string type = m.value("type", "");
    if (type == "welcome" && !joined) {
      joined = true;
      ws.SendText(json{{"type", "join"}, {"game_id", ticket["game_id"]}, {"key", ticket["key"]}}.dump());
    } else if (type == "game_start") {
      seat = m["you"].empty() ? 0 : m["you"][0].get<int>();
      out.last_timestep = m["timestep"].get<int>();
    } else if (type == "state") {
      ++out.states;
      out.last_timestep = m["timestep"].get<int>();
      out.score = m["score"].get<double>();
      if (drop_after && out.states >= *drop_after) {
        ws.Abort();
        out.dropped = true;
        return out;
      }
      const int a = policy(m["state"], seat);
      ws.SendText(json{{"type", "action"}, {"action", a}}.dump());
    } else if (type == "game_over") {
      out.end_reason = m["reason"].get<std::string>();
      out.score = m["score"].get<double>();
      break;
    } else if (type == "error" && m.value("fatal", false)) {
      throw InputError("the server refused the round: " + *frame);
    }
  }
  ws.Close();
  return out;
}

HttpResult SimParticipant::AnswerPage(const StudyConfig& c, const json& stage) {
  const std::string page = stage["stage"].get<std::string>();
  json answers = json::object();
  const std::vector<Question>* qs = page == "background"   ? &c.background_questions
                                    : page == "quiz"       ? &c.quiz
                                    : page == "post_round" ? &c.post_round_questions
                                    : page == "final"      ? &c.final_questions
                                                           : nullptr;
  if (qs) {
    for (const auto& q : *qs) {
      if (q.correct) {
        answers[q.id] = *q.correct;
      } else if (q.attention_expect) {
        answers[q.id] = *q.attention_expect;
      } else if (q.type == Question::Type::kNumber) {
        answers[q.id] = q.min;
      } else if (q.type == Question::Type::kText) {
        answers[q.id] = "fine <b>thanks</b>";
      } else {
        answers[q.id] = q.choices.front();
      }
    }
  }
  return Post("/api/participant/answers", {{"page", page}, {"answers", answers}});
}

json SimParticipant::RunToEnd(const StudyConfig& c, std::function<int(const json&, int)> policy) {
  for (int guard = 0; guard < 100; ++guard) {
    json s = Get();
    const std::string stage = s["stage"].get<std::string>();
    if (stage == "done" || stage == "ended") return s;
    HttpResult r;
    if (stage == "consent") {
      r = Post("/api/participant/consent", {{"agree", true}});
    } else if (stage == "practice" || stage == "round") {
      PlayRound(policy);
      continue;
    } else {
      r = AnswerPage(c, s);
    }
    if (r.status != 200) throw InputError("stage " + stage + ": " + std::to_string(r.status) + " " + r.body);
  }
  throw InputError("the participant did not reach the end");
}

}  // namespace goat::server::study
