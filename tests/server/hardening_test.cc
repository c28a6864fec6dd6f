// Regression tests of the server's security review (issue "Harden the game server"), one per
// finding, over real sockets on loopback (127.0.0.0/8: attackers and bystanders get addresses of
// their own by binding 127.0.0.x).
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "game/check.h"
#include "server/core/limits.h"
#include "server/core/lobby.h"
#include "server/core/log.h"
#include "server/net/bot.h"
#include "server/net/client.h"
#include "server/net/server.h"

namespace goat::server {
namespace {

namespace fs = std::filesystem;
namespace ov = goat::overcooked;
using nlohmann::json;
using std::chrono::milliseconds;

constexpr const char* kToken = "0badc0de0badc0de0badc0de0badc0de";
constexpr const char* kAdmin = "adminadminadminadminadminadmin0123456789";
const std::string kBotHello =
    std::string(R"({"type":"hello","protocol":1,"client":"bot","token":")") + kToken + "\"}";
const std::string kBrowserHello = R"({"type":"hello","protocol":1,"client":"browser"})";

std::string TempDir(const std::string& name) {
  fs::path d = fs::path(testing::TempDir()) / ("goat-harden-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d.string();
}

ServerConfig Config(const std::string& name) {
  ServerConfig c = DefaultServerConfig();
  c.port = 0;
  c.threads = 2;
  c.countdown_ms = 100;
  c.bot_token = kToken;
  c.replays_dir = TempDir(name);
  return c;
}

std::string Url(const Server& s) { return "ws://127.0.0.1:" + std::to_string(s.port()) + "/ws"; }

// A blocking TCP connection to 127.0.0.1:port from `source` (default 127.0.0.1); -1 on failure.
int RawConnect(int port, const char* source = nullptr) {
  int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  if (source) {
    sockaddr_in src{};
    src.sin_family = AF_INET;
    inet_pton(AF_INET, source, &src.sin_addr);
    if (bind(fd, reinterpret_cast<sockaddr*>(&src), sizeof src) != 0) {
      close(fd);
      return -1;
    }
  }
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

void SendAll(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    ssize_t n = send(fd, s.data() + done, s.size() - done, MSG_NOSIGNAL);
    if (n <= 0) return;
    done += static_cast<size_t>(n);
  }
}

// Reads until the peer closes or `ms` pass; `closed` tells which.
std::string ReadFor(int fd, int ms, bool* closed = nullptr) {
  std::string out;
  const auto end = std::chrono::steady_clock::now() + milliseconds(ms);
  if (closed) *closed = false;
  for (;;) {
    const int left = static_cast<int>(
        std::chrono::duration_cast<milliseconds>(end - std::chrono::steady_clock::now()).count());
    if (left <= 0) return out;
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, left) <= 0) return out;
    char buf[4096];
    ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n <= 0) {
      if (closed) *closed = true;
      return out;
    }
    out.append(buf, static_cast<size_t>(n));
  }
}

std::string Http(int port, const std::string& path, const std::string& headers = "",
                 const char* source = nullptr) {
  int fd = RawConnect(port, source);
  if (fd < 0) return "";
  SendAll(fd, "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n" + headers + "\r\n");
  std::string r = ReadFor(fd, 3000);
  close(fd);
  return r;
}

json ReadType(WsClient& c, const std::string& type, int ms = 5000);

// The first error with this code (other messages and errors are skipped).
json ReadError(WsClient& c, const std::string& code, int ms = 5000) {
  const auto end = std::chrono::steady_clock::now() + milliseconds(ms);
  while (std::chrono::steady_clock::now() < end) {
    json e = ReadType(c, "error", 500);
    if (e.is_object() && e["code"] == code) return e;
    if (c.closed()) break;
  }
  return nullptr;
}

json ReadType(WsClient& c, const std::string& type, int ms) {
  const auto end = std::chrono::steady_clock::now() + milliseconds(ms);
  while (std::chrono::steady_clock::now() < end) {
    auto m = c.Read(milliseconds(200));
    if (!m) {
      if (c.closed()) break;
      continue;
    }
    json j = json::parse(*m);
    if (j["type"] == type) return j;
  }
  return nullptr;
}

// Connects `w` to the server and says hello (the welcome is read).
void Hello(WsClient& w, const Server& server, const std::string& hello) {
  w.Connect(Url(server));
  w.SendText(hello);
  (void)ReadType(w, "welcome");
}

std::vector<std::string> Lines(const fs::path& p) {
  std::ifstream in(p);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

// ---- 1. Unbounded work per client ----

TEST(Hardening, ServerDecidesBoundsRecordingAndLockstepNeedsTheBotToken) {
  ServerConfig c = Config("bounds");
  c.max_horizon = 1000;
  Server server(c);
  server.Start();
  WsClient anon;
  anon.Connect(Url(server));
  anon.SendText(R"({"type":"hello","protocol":1,"client":"bot"})");  // no token
  EXPECT_EQ(ReadType(anon, "error")["code"], "unauthorized");
  EXPECT_TRUE(anon.closed() || !anon.Read(milliseconds(2000)));

  WsClient bot;
  bot.Connect(Url(server));
  bot.SendText(kBotHello);
  ASSERT_FALSE(ReadType(bot, "welcome").is_null());
  bot.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"agent","agent":"greedy"},{"kind":"agent","agent":"greedy"}],"sync":"lockstep","horizon":100000})");
  json e = ReadType(bot, "error");
  EXPECT_EQ(e["code"], "bad_message");
  EXPECT_NE(e["message"].get<std::string>().find("horizon"), std::string::npos);
  bot.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"record":true})");
  e = ReadType(bot, "error");
  EXPECT_EQ(e["code"], "not_allowed");  // the server does not record bot games by default
  EXPECT_NE(e["message"].get<std::string>().find("record"), std::string::npos);

  WsClient browser;
  Hello(browser, server, kBrowserHello);
  browser.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"agent","agent":"greedy"},{"kind":"agent","agent":"greedy"}],"sync":"lockstep"})");
  EXPECT_EQ(ReadType(browser, "error")["code"], "not_allowed");  // unpaced games need the bot token
}

TEST(Hardening, BotsHonourFreePlayOff) {
  ServerConfig c = Config("nofree");
  c.free_play = false;
  Server server(c);
  server.Start();
  WsClient bot;
  Hello(bot, server, kBotHello);
  bot.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}]})");
  json e = ReadType(bot, "error");
  EXPECT_EQ(e["code"], "not_allowed");
  EXPECT_NE(e["message"].get<std::string>().find("free play"), std::string::npos);
}

TEST(Hardening, EachAddressHasABudgetOfGamesAndOfSteps) {
  ServerConfig c = Config("budget");
  c.max_games_per_ip = 2;
  c.max_steps_per_s_per_ip = 200;
  Server server(c);
  server.Start();
  // Two games from one address are fine; the third is refused; another address may still play.
  std::vector<std::unique_ptr<WsClient>> held;
  const std::string create =
      R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"horizon":2000})";
  for (int i = 0; i < 3; ++i) {
    held.push_back(std::make_unique<WsClient>());
    held.back()->Connect(Url(server));
    held.back()->SendText(kBotHello);
    (void)ReadType(*held.back(), "welcome");
    held.back()->SendText(create);
    if (i < 2) {
      EXPECT_FALSE(ReadType(*held.back(), "game_start").is_null()) << i;
    }
  }
  json refused = ReadType(*held[2], "error");
  EXPECT_EQ(refused["code"], "capacity");
  EXPECT_NE(refused["message"].get<std::string>().find("address"), std::string::npos);
  held.clear();
  for (int i = 0; i < 100 && server.lobby().num_games() > 0; ++i) std::this_thread::sleep_for(milliseconds(20));
  // Lockstep steps of one address are paced by its budget: 400 steps at 200/s take ≥ 1.5 s.
  BotOptions o;
  o.url = Url(server);
  o.token = kToken;
  o.lockstep = true;
  o.horizon = 400;
  const auto t0 = std::chrono::steady_clock::now();
  auto g = PlayAsBot(o);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(g[0].steps, 400);
  EXPECT_GE(s, 1.5) << "400 lockstep steps in " << s << " s despite a budget of 200 steps/s";
  EXPECT_GT(server.metrics().budget_waits.load(), 0u);
}

TEST(Hardening, ReplayIsStreamedToDiskAsTheGameRuns) {
  ServerConfig c = Config("stream");
  Server server(c);
  server.Start();
  WsClient human;
  Hello(human, server, kBrowserHello);
  human.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"greedy"}],"horizon":40,"tick_ms":50})");
  ASSERT_FALSE(ReadType(human, "game_start").is_null());
  int states = 0;
  while (states < 20) {
    auto m = human.Read(milliseconds(3000));
    ASSERT_TRUE(m.has_value());
    if (json::parse(*m)["type"] == "state") ++states;
  }
  // Mid-game: the steps so far are in the .part file already.
  fs::path part;
  for (const auto& e : fs::directory_iterator(c.replays_dir))
    if (e.path().string().find(".jsonl.part") != std::string::npos) part = e.path();
  ASSERT_FALSE(part.empty()) << "no replay file while the game runs";
  EXPECT_GE(Lines(part).size(), 19u);
  json over = ReadType(human, "game_over");
  ASSERT_EQ(over["reason"], "horizon");
  // game_over came after the replay was made durable: the final file is complete at once.
  fs::path done = part;
  done.replace_extension("");  // strip .part
  ASSERT_TRUE(fs::exists(done)) << done;
  auto lines = Lines(done);
  ASSERT_EQ(lines.size(), 41u);
  json end = json::parse(lines.back());
  EXPECT_EQ(end["game_over"]["reason"], "horizon");
  EXPECT_EQ(end["game_over"]["steps"], 40);
  EXPECT_FALSE(end["game_over"]["truncated"].get<bool>());
}

TEST(Hardening, RecordingStopsAtTheQuotaAndTheReplaySaysSo) {
  const std::string dir = TempDir("quota");
  std::stringstream logged;
  log::Configure("info", "json", &logged);
  const ov::Layout layout = ov::Layout::Load("cramped_room");
  StepRecord step;
  step.layout = &layout;
  step.state = layout.start_state();
  step.trial_id = "gq";
  step.player_ids = {"a", "b"};
  step.is_human = {true, false};
  const size_t line_bytes = StepRecordJson(step).size() + 1;
  {
    // Room for exactly five steps: the sixth does not fit, and the store is full.
    ReplayStore store(dir, line_bytes * 5);
    store.Recover();
    auto rec = store.Open("20261218T000000Z_cramped_room_gq.jsonl");
    ASSERT_TRUE(rec);
    for (int i = 0; i < 20; ++i) rec->Step(step);
    bool durable = false;
    rec->End("horizon", 20, 0, [&] { durable = true; });
    store.Flush();
    EXPECT_TRUE(durable);
    EXPECT_GT(store.quota_hits(), 0u);
    EXPECT_EQ(store.Open("20261218T000001Z_cramped_room_gr.jsonl"), nullptr);  // full
  }
  log::Configure("info", "text");
  auto lines = Lines(fs::path(dir) / "20261218T000000Z_cramped_room_gq.jsonl");
  ASSERT_EQ(lines.size(), 6u);  // 5 steps fit, then the end line
  EXPECT_TRUE(json::parse(lines.back())["game_over"]["truncated"].get<bool>());
  EXPECT_NE(logged.str().find("replay_quota_reached"), std::string::npos);
}

TEST(Hardening, ReplaysSayWhyTheGameEndedAndShutdownStillDeliversGameOver) {
  ServerConfig c = Config("reasons");
  auto server = std::make_unique<Server>(c);
  server->Start();
  const std::string create =
      R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"tick_ms":50})";
  auto play = [&](WsClient& w) {
    Hello(w, *server, kBrowserHello);
    w.SendText(create);
    ASSERT_FALSE(ReadType(w, "game_start").is_null());
    ASSERT_FALSE(ReadType(w, "state").is_null());
  };
  WsClient leaver, dropper, stayer;
  play(leaver);
  leaver.SendText(R"({"type":"leave"})");
  EXPECT_EQ(ReadType(leaver, "game_over")["reason"], "left");
  play(dropper);
  dropper.Abort();
  play(stayer);
  std::thread stop([&] {
    server->Stop();
    server->Wait(false);
  });
  // The recorded game's game_over comes after its replay's fsync, and still before the close.
  EXPECT_EQ(ReadType(stayer, "game_over")["reason"], "server_shutdown");
  stop.join();
  server.reset();
  std::multiset<std::string> reasons;
  for (const auto& e : fs::directory_iterator(c.replays_dir)) {
    ASSERT_EQ(e.path().extension(), ".jsonl") << e.path();
    reasons.insert(json::parse(Lines(e.path()).back())["game_over"]["reason"].get<std::string>());
  }
  EXPECT_EQ(reasons, (std::multiset<std::string>{"leave", "disconnect", "server_shutdown"}));
}

TEST(Hardening, PipelinedRequestsAreRateLimited) {
  ServerConfig c = Config("pipeline");
  Server server(c);
  const int port = server.Start();
  int fd = RawConnect(port);
  std::string many;
  for (int i = 0; i < 200; ++i) many += "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
  SendAll(fd, many);
  bool closed = false;
  std::string r = ReadFor(fd, 3000, &closed);
  close(fd);
  size_t ok = 0;
  for (size_t at = r.find("HTTP/1.1 200"); at != std::string::npos; at = r.find("HTTP/1.1 200", at + 1)) ++ok;
  EXPECT_LE(ok, 70u);
  EXPECT_GE(ok, 50u);
  EXPECT_NE(r.find("HTTP/1.1 429"), std::string::npos);
  EXPECT_TRUE(closed);
}

TEST(Hardening, HeadHasNoBodyAndAStudyServerNamesNoAgents) {
  ServerConfig c = Config("head");
  c.free_play = false;
  Server server(c);
  const int port = server.Start();
  int fd = RawConnect(port);
  SendAll(fd, "HEAD /healthz HTTP/1.1\r\nHost: x\r\n\r\nGET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
  std::string r = ReadFor(fd, 2000);
  close(fd);
  // Two responses: the HEAD's headers (no body), then the GET's with its body once.
  EXPECT_EQ(r.rfind("HTTP/1.1 200", 0), 0u) << r;
  const size_t second = r.find("HTTP/1.1 200", 10);
  ASSERT_NE(second, std::string::npos) << r;
  EXPECT_EQ(r.substr(0, second).find("status"), std::string::npos) << "HEAD sent a body: " << r;
  EXPECT_NE(r.substr(second).find("{\"status\":\"ok\"}"), std::string::npos);
  std::string lobby = Http(port, "/api/lobby");
  EXPECT_NE(lobby.find("\"agents\":[]"), std::string::npos) << lobby;
  EXPECT_EQ(lobby.find("greedy"), std::string::npos) << lobby;
}

// ---- 2. Descriptor exhaustion ----

TEST(Hardening, HttpConnectionsCountAgainstTheCapsAndHealthzStaysUp) {
  ServerConfig c = Config("fds");
  c.max_connections_per_ip = 8;
  Server server(c);
  const int port = server.Start();
  std::vector<int> fds;
  for (int i = 0; i < 60; ++i) fds.push_back(RawConnect(port, "127.0.0.3"));  // half-open, silent
  std::this_thread::sleep_for(milliseconds(300));
  int closed_by_server = 0;
  for (int fd : fds) {
    bool closed = false;
    if (fd >= 0) ReadFor(fd, 20, &closed);
    closed_by_server += closed;
  }
  EXPECT_GE(closed_by_server, 52);  // all but the 8 the address may hold
  const auto t0 = std::chrono::steady_clock::now();
  std::string h = Http(port, "/healthz", "", "127.0.0.4");
  EXPECT_NE(h.find("200 OK"), std::string::npos) << h;
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));
  for (int fd : fds)
    if (fd >= 0) close(fd);
  EXPECT_GT(server.metrics().refused_connections.load(), 50u);
}

TEST(Hardening, SlowHeadersTimeOut) {
  ServerConfig c = Config("slow");
  c.http_timeout_ms = 400;
  Server server(c);
  const int port = server.Start();
  int fd = RawConnect(port);
  ASSERT_GE(fd, 0);
  const auto t0 = std::chrono::steady_clock::now();
  bool closed = false;
  for (int i = 0; i < 30 && !closed; ++i) {  // one header byte every 100 ms
    SendAll(fd, "G");
    ReadFor(fd, 100, &closed);
  }
  EXPECT_TRUE(closed);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));
  close(fd);
}

TEST(Hardening, AcceptBacksOffWhenDescriptorsRunOut) {
#if defined(__SANITIZE_ADDRESS__)
  // The sanitizers' runtime needs descriptors of its own (its memory checks open pipes): with the
  // table full it reports false errors. The release build runs this test.
  GTEST_SKIP() << "needs free descriptors for the sanitizer runtime";
#endif
  ServerConfig c = Config("emfile");
  Server server(c);
  const int port = server.Start();
  // This process's descriptors are used up, then five are freed for clients, which wait in the
  // listen backlog: the server's accept fails with EMFILE.
  rlimit old{};
  getrlimit(RLIMIT_NOFILE, &old);
  rlimit low = old;
  low.rlim_cur = 256;
  setrlimit(RLIMIT_NOFILE, &low);
  std::vector<int> filler;
  for (;;) {
    int fd = open("/dev/null", O_RDONLY | O_CLOEXEC);
    if (fd < 0) break;
    filler.push_back(fd);
  }
  for (int i = 0; i < 5 && !filler.empty(); ++i) {
    close(filler.back());
    filler.pop_back();
  }
  std::vector<int> clients;
  for (int i = 0; i < 5; ++i) {
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd < 0) break;
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
    (void)connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    clients.push_back(fd);
  }
  rusage r0{}, r1{};
  getrusage(RUSAGE_SELF, &r0);
  std::this_thread::sleep_for(milliseconds(1000));
  getrusage(RUSAGE_SELF, &r1);
  auto cpu = [](const rusage& r) {
    return r.ru_utime.tv_sec + r.ru_stime.tv_sec + (r.ru_utime.tv_usec + r.ru_stime.tv_usec) / 1e6;
  };
  const double busy = cpu(r1) - cpu(r0);
  const uint64_t backoffs = server.metrics().accept_backoffs.load();
  for (int fd : filler) close(fd);
  setrlimit(RLIMIT_NOFILE, &old);
  EXPECT_GT(backoffs, 0u);
  EXPECT_LT(busy, 0.3) << "the accept loop spun for " << busy << " s of CPU in 1 s";
  for (int fd : clients) close(fd);
  std::this_thread::sleep_for(milliseconds(300));
  EXPECT_NE(Http(port, "/healthz").find("200 OK"), std::string::npos);
}

// ---- 3. Capacity squatting ----

TEST(Hardening, HelloMustArriveInTime) {
  ServerConfig c = Config("hello");
  c.hello_timeout_ms = 300;
  Server server(c);
  server.Start();
  WsClient quiet;
  quiet.Connect(Url(server));
  json e = ReadType(quiet, "error", 3000);
  EXPECT_EQ(e["code"], "not_hello");
  EXPECT_FALSE(quiet.Read(milliseconds(2000)).has_value());
  EXPECT_EQ(quiet.close_code(), kClosePolicy);
  EXPECT_EQ(server.metrics().hello_timeouts.load(), 1u);
}

TEST(Hardening, IdleConnectionsWithoutAGameCloseAndGamesHaveAWallClockLimit) {
  ServerConfig c = Config("idle");
  c.idle_timeout_s = 1;
  c.hello_timeout_ms = 200;  // the idle checks start when the hello deadline passes
  c.max_game_minutes = 1;
  Server server(c);
  server.Start();
  WsClient w;
  Hello(w, server, kBrowserHello);
  w.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"horizon":1000,"tick_ms":100})");
  json e = ReadType(w, "error");
  EXPECT_EQ(e["code"], "bad_message");  // 100 s of play over a 1-minute limit
  EXPECT_NE(e["message"].get<std::string>().find("minutes"), std::string::npos);
  EXPECT_FALSE(w.Read(milliseconds(3000)).has_value());  // then silence: closed as idle
  EXPECT_TRUE(w.closed());
  EXPECT_EQ(w.close_code(), kCloseNormal);
}

TEST(Hardening, AnOpenSeatNobodyJoinsExpires) {
  ServerConfig c = Config("expire");
  c.open_seat_timeout_s = 1;
  Server server(c);
  server.Start();
  WsClient human;
  Hello(human, server, kBrowserHello);
  human.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}]})");
  ASSERT_EQ(ReadType(human, "waiting")["reason"], "partner");
  json over = ReadType(human, "game_over", 4000);
  EXPECT_EQ(over["reason"], "expired");
  for (int i = 0; i < 50 && server.lobby().num_games() > 0; ++i) std::this_thread::sleep_for(milliseconds(20));
  EXPECT_EQ(server.lobby().num_games(), 0u);
}

TEST(Hardening, ForwardedAddressOnlyFromATrustedProxy) {
  for (bool trusted : {true, false}) {
    ServerConfig c = Config("proxy");
    c.max_connections_per_ip = 2;
    if (trusted) c.trusted_proxies = {"127.0.0.1"};
    Server server(c);
    const int port = server.Start();
    auto keep_open = [&](const std::string& client) {
      int fd = RawConnect(port);
      SendAll(fd, "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Forwarded-For: " + client + "\r\n\r\n");
      std::string r = ReadFor(fd, 300);
      return std::make_pair(fd, r);
    };
    auto a = keep_open("203.0.113.7");
    auto b = keep_open("203.0.113.7");
    auto third = keep_open("203.0.113.7");
    auto other = keep_open("203.0.113.8");
    EXPECT_NE(a.second.find("200 OK"), std::string::npos);
    EXPECT_NE(b.second.find("200 OK"), std::string::npos);
    EXPECT_EQ(third.second.find("200 OK"), std::string::npos) << "trusted=" << trusted;
    if (trusted) {
      EXPECT_NE(third.second.find("503"), std::string::npos);
      EXPECT_NE(other.second.find("200 OK"), std::string::npos);  // another client behind the proxy
    } else {
      EXPECT_EQ(other.second.find("200 OK"), std::string::npos);  // the header is ignored: one address
    }
    for (auto* p : {&a, &b, &third, &other})
      if (p->first >= 0) close(p->first);
  }
}

// ---- 5. Privacy ----

TEST(Hardening, ReplaysAndMetricsNeedTheAdminTokenWhenFreePlayIsOff) {
  ServerConfig c = Config("privacy");
  c.free_play = false;
  {
    Server server(c);  // no admin token configured: the routes do not exist
    const int port = server.Start();
    EXPECT_NE(Http(port, "/api/replays").find("404"), std::string::npos);
    EXPECT_NE(Http(port, "/api/admin/metrics").find("404"), std::string::npos);
  }
  c.admin_token = kAdmin;
  std::ofstream(fs::path(c.replays_dir) / "20261218T000000Z_cramped_room_gx.jsonl") << "{}\n";
  Server server(c);
  const int port = server.Start();
  EXPECT_NE(Http(port, "/api/replays").find("401"), std::string::npos);
  EXPECT_NE(Http(port, "/replays/20261218T000000Z_cramped_room_gx.jsonl").find("401"), std::string::npos);
  const std::string auth = std::string("Authorization: Bearer ") + kAdmin + "\r\n";
  std::string list = Http(port, "/api/replays", auth);
  EXPECT_NE(list.find("200 OK"), std::string::npos);
  EXPECT_NE(list.find("gx.jsonl"), std::string::npos);
  EXPECT_NE(Http(port, "/replays/20261218T000000Z_cramped_room_gx.jsonl", auth).find("200 OK"), std::string::npos);
  EXPECT_NE(Http(port, "/api/admin/metrics", auth).find("\"games_live\""), std::string::npos);
  // Failed attempts are limited: after 10 wrong tokens in a minute the address's guesses get 429,
  // the WebSocket admin hello counts against the same address, and the right token still works.
  for (int i = 0; i < 10; ++i) Http(port, "/api/replays", "Authorization: Bearer wrong\r\n");
  EXPECT_NE(Http(port, "/api/replays", "Authorization: Bearer wrong\r\n").find("429"), std::string::npos);
  EXPECT_NE(Http(port, "/api/replays", auth).find("200 OK"), std::string::npos);
  WsClient ws;
  ws.Connect("ws://127.0.0.1:" + std::to_string(port) + "/ws");
  ws.SendText(R"({"type":"hello","protocol":1,"client":"admin","token":"guess"})");
  EXPECT_NE(ReadType(ws, "error").dump().find("too many wrong admin tokens"), std::string::npos);
  ws.Abort();
  WsClient right;
  right.Connect("ws://127.0.0.1:" + std::to_string(port) + "/ws");
  right.SendText(std::string(R"({"type":"hello","protocol":1,"client":"admin","token":")") + kAdmin + "\"}");
  EXPECT_EQ(ReadType(right, "welcome")["type"], "welcome");
  right.Abort();
}

TEST(Hardening, HealthzCarriesNoDataAndIdsAreRandom) {
  ServerConfig c = Config("ids");
  Server server(c);
  const int port = server.Start();
  std::string h = Http(port, "/healthz");
  EXPECT_EQ(h.substr(h.find("\r\n\r\n") + 4), "{\"status\":\"ok\"}\n");
  std::set<std::string> ids;
  for (int i = 0; i < 3; ++i) {
    WsClient w;
    w.Connect(Url(server));
    w.SendText(kBrowserHello);
    json welcome = ReadType(w, "welcome");
    const std::string id = welcome["conn_id"];
    EXPECT_EQ(id.size(), 32u);
    EXPECT_EQ(id.find_first_not_of("0123456789abcdef"), std::string::npos);
    ids.insert(id);
    w.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}]})");
    const std::string game = ReadType(w, "waiting")["game_id"];
    EXPECT_EQ(game.size(), 33u);  // "g" + 128 bits
  }
  EXPECT_EQ(ids.size(), 3u);
}

// ---- 6. Smaller findings ----

TEST(Hardening, FramingErrorsGet400AndCloseTheConnection) {
  ServerConfig c = Config("framing");
  Server server(c);
  const int port = server.Start();
  for (const std::string& bad :
       {std::string("GET / HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip\r\n\r\n"),
        std::string("GET / HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\nContent-Length: 3\r\n\r\n0\r\n\r\n"),
        std::string("NOT A REQUEST\r\n\r\n"),
        std::string("GET / HTTP/1.1\r\nHost: x\r\nContent-Length: zz\r\n\r\n")}) {
    int fd = RawConnect(port);
    // A second, smuggled request follows; it must never be answered.
    SendAll(fd, bad + "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n");
    bool closed = false;
    std::string r = ReadFor(fd, 2000, &closed);
    close(fd);
    EXPECT_EQ(r.rfind("HTTP/1.1 400", 0), 0u) << bad << " -> " << r;
    EXPECT_EQ(r.find("\"status\":\"ok\""), std::string::npos) << "served the smuggled request: " << r;
    EXPECT_TRUE(closed);
  }
}

TEST(Hardening, ResponsesCarrySecurityHeadersAndSymlinksStayInside) {
  ServerConfig c = Config("headers");
  const fs::path web = fs::path(TempDir("web"));
  for (const auto& e : fs::directory_iterator(FindStaticDir()))
    if (e.is_regular_file()) fs::copy_file(e.path(), web / e.path().filename());
  fs::create_symlink("/etc/hostname", web / "link.txt");
  c.static_dir = web.string();
  Server server(c);
  const int port = server.Start();
  for (const char* path : {"/", "/nowhere"}) {
    std::string r = Http(port, path);
    EXPECT_NE(r.find("Content-Security-Policy: default-src 'self'"), std::string::npos) << path;
    EXPECT_NE(r.find("X-Frame-Options: DENY"), std::string::npos) << path;
    EXPECT_NE(r.find("X-Content-Type-Options: nosniff"), std::string::npos) << path;
  }
  EXPECT_NE(Http(port, "/static/link.txt").find("404"), std::string::npos);
  EXPECT_NE(Http(port, "/static/style.css").find("200 OK"), std::string::npos);
}

TEST(Hardening, OriginsComeFromTheConfigNotTheHostHeader) {
  ServerConfig c = Config("origin");
  c.allowed_origins = {"https://play.example.org"};
  Server server(c);
  server.Start();
  WsClient good, own, evil;
  EXPECT_NO_THROW(good.Connect(Url(server), std::chrono::seconds(3), "https://play.example.org"));
  // The request's own Host is no longer enough (DNS rebinding).
  EXPECT_THROW(own.Connect(Url(server), std::chrono::seconds(3), "http://127.0.0.1:" + std::to_string(server.port())),
               InputError);
  EXPECT_THROW(evil.Connect(Url(server), std::chrono::seconds(3), "http://evil.example"), InputError);
}

TEST(Hardening, WebSocketLimitsAndPingFlood) {
  ServerConfig c = Config("wslimits");
  Server server(c);
  server.Start();
  {
    WsClient w;  // too big: error first, then 1009
    Hello(w, server, kBrowserHello);
    w.SendText("{\"type\":\"ping\",\"client_ms\":1,\"pad\":\"" + std::string(2'000'000, 'a') + "\"}");
    json e = ReadType(w, "error");
    EXPECT_NE(e["message"].get<std::string>().find("4096"), std::string::npos);
    EXPECT_FALSE(w.Read(milliseconds(2000)).has_value());
    EXPECT_EQ(w.close_code(), kCloseTooBig);
  }
  {
    WsClient w;  // invalid UTF-8: error first, then 1007
    Hello(w, server, kBrowserHello);
    w.SendText("{\"type\":\"ping\",\"client_ms\":1,\"x\":\"\xc3\x28\"}");
    json e = ReadType(w, "error");
    ASSERT_TRUE(e.is_object());
    EXPECT_NE(e["message"].get<std::string>().find("UTF-8"), std::string::npos);
    EXPECT_TRUE(e["fatal"].get<bool>());
    EXPECT_FALSE(w.Read(milliseconds(2000)).has_value());
    EXPECT_EQ(w.close_code(), kCloseBadPayload);
  }
  {
    WsClient w;  // valid multi-byte UTF-8 in a fragmented-looking long message still plays
    Hello(w, server, kBrowserHello);
    w.SendText("{\"type\":\"ping\",\"client_ms\":1}");
    EXPECT_FALSE(ReadType(w, "pong").is_null());
    w.SendText("{\"type\":\"join\",\"game_id\":\"g\xc3\xa9\xe2\x82\xac\xf0\x9f\x8d\xb2\"}");
    EXPECT_EQ(ReadType(w, "error")["code"], "no_such_game");  // parsed: valid UTF-8
    w.SendBinary("\x01");
    EXPECT_EQ(ReadType(w, "error")["code"], "bad_message");  // binary frames are still refused
  }
  {
    WsClient w;  // ping flood
    Hello(w, server, kBrowserHello);
    for (int i = 0; i < 40 && !w.closed(); ++i) w.Ping();
    EXPECT_FALSE(ReadType(w, "never", 2000).is_object());
    EXPECT_EQ(w.close_code(), kClosePolicy);
  }
}

TEST(Hardening, FailedJoinFreesTheConnectionAndUnseatedLockstepActionsAreLimited) {
  ServerConfig c = Config("join");
  Server server(c);
  server.Start();
  WsClient a, b, late;
  for (WsClient* w : {&a, &b, &late}) {
    Hello(*w, server, kBotHello);
  }
  a.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}],"sync":"lockstep"})");
  const std::string id = ReadType(a, "waiting")["game_id"];
  b.SendText(R"({"type":"join","game_id":")" + id + "\"}");
  ASSERT_FALSE(ReadType(b, "game_start").is_null());
  late.SendText(R"({"type":"join","game_id":")" + id + "\"}");
  EXPECT_EQ(ReadType(late, "error")["code"], "game_full");
  std::this_thread::sleep_for(milliseconds(100));
  // Not "already in a game": the failed join left the connection free. Its lockstep actions
  // are rate-limited like any message (it holds no seat).
  for (int i = 0; i < 100; ++i) late.SendText(R"({"type":"action","action":4,"t":0})");
  EXPECT_FALSE(ReadError(late, "rate_limited").is_null());
  std::this_thread::sleep_for(milliseconds(1100));
  late.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"horizon":5,"tick_ms":50})");
  EXPECT_FALSE(ReadType(late, "game_start").is_null());
}

// ---- 7. Logs ----

TEST(Hardening, LogsAreJsonLinesWithEventsAndNoSecrets) {
  std::stringstream out;
  log::Configure("info", "json", &out);
  {
    ServerConfig c = Config("logs");
    c.admin_token = kAdmin;
    Server server(c);
    server.Start();
    BotOptions o;
    o.url = Url(server);
    o.token = kToken;
    o.horizon = 10;
    o.tick_ms = 50;
    EXPECT_EQ(PlayAsBot(o)[0].steps, 10);
    WsClient bad;
    bad.Connect(Url(server));
    bad.SendText(R"({"type":"hello","protocol":1,"client":"admin","token":"guess"})");
    (void)ReadType(bad, "error");
    bad.Abort();
    server.Stop();
    server.Wait(false);
  }
  log::Configure("info", "text");
  std::set<std::string> events;
  std::string line;
  std::istringstream in(out.str());
  int lines = 0;
  while (std::getline(in, line)) {
    json j = json::parse(line, nullptr, false);
    ASSERT_FALSE(j.is_discarded()) << line;
    ASSERT_TRUE(j.contains("ts") && j.contains("level") && j.contains("event")) << line;
    events.insert(j["event"].get<std::string>());
    ++lines;
  }
  for (const char* e : {"server_start", "connection_open", "connection_close", "game_start", "game_end", "refused"})
    EXPECT_TRUE(events.count(e)) << e << " not logged in " << out.str();
  EXPECT_EQ(out.str().find(kToken), std::string::npos);
  EXPECT_EQ(out.str().find(kAdmin), std::string::npos);
  EXPECT_EQ(out.str().find("guess"), std::string::npos);
  EXPECT_GT(lines, 5);
}

}  // namespace
}  // namespace goat::server
