#include "server/net/server.h"

#include <algorithm>
#include <utility>  // Boost 1.74 asio/awaitable.hpp needs std::exchange

#include <boost/asio.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/beast.hpp>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "game/check.h"
#include "server/core/lobby.h"
#include "server/core/session.h"

namespace goat::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

namespace {

// A game's strand and timer.
class AsioHost final : public GameHost, public std::enable_shared_from_this<AsioHost> {
 public:
  AsioHost(asio::io_context& ioc, std::function<void()> on_timer)
      : strand_(asio::make_strand(ioc)), timer_(strand_), on_timer_(std::move(on_timer)) {}
  void Post(std::function<void()> fn) override { asio::post(strand_, std::move(fn)); }
  void Arm(std::optional<TimePoint> at) override {
    if (!at) {
      ++generation_;
      armed_ = false;
      timer_.cancel();
      return;
    }
    if (armed_ && armed_at_ == *at) return;  // already waiting for this very instant
    const uint64_t gen = ++generation_;
    armed_at_ = *at;
    armed_ = true;
    timer_.expires_at(*at);
    timer_.async_wait([self = shared_from_this(), gen](beast::error_code ec) {
      if (ec || gen != self->generation_) return;
      self->armed_ = false;
      self->on_timer_();
    });
  }

 private:
  asio::strand<asio::io_context::executor_type> strand_;
  asio::steady_timer timer_;
  std::function<void()> on_timer_;
  uint64_t generation_ = 0;
  TimePoint armed_at_{};
  bool armed_ = false;
};

const char* MimeType(const std::string& path) {
  auto ends = [&](const char* ext) {
    size_t n = std::strlen(ext);
    return path.size() >= n && path.compare(path.size() - n, n, ext) == 0;
  };
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".js") || ends(".mjs")) return "text/javascript; charset=utf-8";
  if (ends(".css")) return "text/css; charset=utf-8";
  if (ends(".json")) return "application/json";
  if (ends(".jsonl")) return "application/x-ndjson";
  if (ends(".png")) return "image/png";
  if (ends(".svg")) return "image/svg+xml";
  if (ends(".ico")) return "image/x-icon";
  return "application/octet-stream";
}

// A relative path of plain segments (letters, digits, '-', '_', '.'; no "..", no hidden files).
bool SafeRelativePath(const std::string& p) {
  if (p.empty() || p.size() > 200) return false;
  std::stringstream ss(p);
  std::string seg;
  while (std::getline(ss, seg, '/')) {
    if (seg.empty() || seg[0] == '.') return false;
    for (char c : seg)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
        return false;
  }
  return p.back() != '/';
}

bool ReadFile(const std::filesystem::path& path, std::string* out) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return false;
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::stringstream ss;
  ss << in.rdbuf();
  *out = ss.str();
  return true;
}

}  // namespace

class WsConnection;

struct Server::Impl {
  explicit Impl(ServerConfig c)
      : config(std::move(c)), static_dir(FindStaticDir(config.static_dir)), acceptor(ioc) {
    lobby = std::make_unique<Lobby>(
        config,
        [this](std::function<void()> on_timer) -> std::shared_ptr<GameHost> {
          return std::make_shared<AsioHost>(ioc, std::move(on_timer));
        },
        [] { return Clock::now(); }, &metrics);
  }

  void DoAccept();
  bool AdmitConnection(const std::string& ip);
  void ReleaseConnection(const std::string& ip, uint64_t id);
  void Shutdown();

  ServerConfig config;
  std::string static_dir;
  Metrics metrics;
  asio::io_context ioc;
  std::optional<asio::executor_work_guard<asio::io_context::executor_type>> work;
  tcp::acceptor acceptor;
  std::vector<std::thread> threads;
  std::unique_ptr<Lobby> lobby;
  int port = 0;

  std::mutex conn_mu;
  std::map<std::string, int> per_ip;
  std::map<uint64_t, std::weak_ptr<WsConnection>> connections;
  int num_connections = 0;
  std::atomic<uint64_t> next_conn_id{1};

  std::mutex stop_mu;
  std::condition_variable stop_cv;
  bool stop_requested = false;
  bool shut_down = false;
};

// One WebSocket connection: read loop, bounded send queue, close handshake.
class WsConnection final : public Connection, public std::enable_shared_from_this<WsConnection> {
 public:
  WsConnection(Server::Impl& server, tcp::socket socket, std::string ip, uint64_t id)
      : server_(server), ws_(std::move(socket)), ip_(std::move(ip)), id_(id) {}
  ~WsConnection() override { server_.metrics.connections.fetch_sub(1, std::memory_order_relaxed); }

  void Run(http::request<http::string_body> req) {
    server_.metrics.connections.fetch_add(1, std::memory_order_relaxed);
    websocket::stream_base::timeout t{};
    t.handshake_timeout = std::chrono::seconds(30);
    t.idle_timeout = std::chrono::seconds(15);  // Beast pings after 7.5 s of silence
    t.keep_alive_pings = true;
    ws_.set_option(t);
    // Frames up to 1 MiB are read whole so the session can answer an oversized one with an
    // error and a clean 1009 close; larger ones make Beast drop the connection.
    ws_.read_message_max(1 << 20);
    ws_.auto_fragment(false);
    ws_.set_option(websocket::stream_base::decorator([](websocket::response_type& res) {
      res.set(http::field::server, "goat-overcooked");
    }));
    req_ = std::move(req);
    ws_.async_accept(req_, [self = shared_from_this()](beast::error_code ec) {
      self->OnAccept(ec);
    });
  }

  void Send(std::shared_ptr<const std::string> message, bool control) override {
    asio::post(ws_.get_executor(), [self = shared_from_this(), message = std::move(message),
                                    control]() mutable { self->Enqueue(std::move(message), control); });
  }

  void Close(uint16_t code, const std::string& reason) override {
    asio::post(ws_.get_executor(), [self = shared_from_this(), code, reason] {
      if (self->gone_ || self->closing_) return;
      self->closing_ = true;
      self->queue_.push_back({nullptr, true, code, reason});
      self->DoWrite();
    });
  }

 private:
  struct Item {
    std::shared_ptr<const std::string> message;  // null: a close frame
    bool control = false;
    uint16_t code = 0;
    std::string reason;
  };

  void OnAccept(beast::error_code ec) {
    if (ec) return Gone();
    session_ = std::make_unique<Session>(*server_.lobby, weak_from_this(), id_);
    DoRead();
  }

  void DoRead() {
    ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, size_t n) {
      self->OnRead(ec, n);
    });
  }

  void OnRead(beast::error_code ec, size_t n) {
    if (ec) {
      // message_too_big: Beast answers with close code 1009 itself.
      return Gone();
    }
    if (!ws_.got_text()) {
      session_->OnBinary();
    } else {
      auto data = buffer_.data();
      session_->OnText(std::string_view(static_cast<const char*>(data.data()), n));
    }
    buffer_.consume(buffer_.size());
    if (!gone_ && !session_->closed()) DoRead();
  }

  void Enqueue(std::shared_ptr<const std::string> message, bool control) {
    if (gone_ || closing_) return;
    if (!control && !queue_.empty() && !queue_.back().control && queue_.back().message) {
      queue_.back().message = std::move(message);  // newest state wins
      server_.metrics.states_coalesced.fetch_add(1, std::memory_order_relaxed);
      return;
    }
    if (control && ++pending_control_ > kMaxPendingControl) {
      // A client that takes nothing for this long is stuck: drop it rather than grow.
      beast::get_lowest_layer(ws_).close();
      return Gone();
    }
    queue_.push_back({std::move(message), control, 0, {}});
    DoWrite();
  }

  void DoWrite() {
    if (writing_ || queue_.empty() || gone_) return;
    inflight_ = std::move(queue_.front());
    queue_.pop_front();
    if (inflight_.control) --pending_control_;
    writing_ = true;
    if (!inflight_.message) {
      ws_.async_close(websocket::close_reason(static_cast<websocket::close_code>(inflight_.code), inflight_.reason),
                      [self = shared_from_this()](beast::error_code) {
                        self->writing_ = false;
                        self->Gone();
                      });
      return;
    }
    ws_.text(true);
    ws_.async_write(asio::buffer(*inflight_.message),
                    [self = shared_from_this()](beast::error_code ec, size_t) {
                      self->writing_ = false;
                      self->inflight_ = {};
                      if (ec) return self->Gone();
                      self->DoWrite();
                    });
  }

  void Gone() {
    if (gone_) return;
    gone_ = true;
    queue_.clear();
    if (session_) session_->OnClosed();
    server_.ReleaseConnection(ip_, id_);
  }

  static constexpr int kMaxPendingControl = 512;
  Server::Impl& server_;
  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  http::request<http::string_body> req_;
  std::string ip_;
  uint64_t id_;
  std::unique_ptr<Session> session_;
  std::deque<Item> queue_;
  Item inflight_;
  int pending_control_ = 0;
  bool writing_ = false;
  bool closing_ = false;
  bool gone_ = false;
};

// Plain HTTP: static files, health, lobby data, replays; upgrades /ws to a WsConnection.
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(Server::Impl& server, tcp::socket socket) : server_(server), stream_(std::move(socket)) {}

  void Run() {
    beast::error_code ec;
    auto ep = stream_.socket().remote_endpoint(ec);
    ip_ = ec ? "?" : ep.address().to_string();
    DoRead();
  }

 private:
  void DoRead() {
    parser_.emplace();
    parser_->body_limit(16 * 1024);
    parser_->header_limit(16 * 1024);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, size_t) { self->OnRead(ec); });
  }

  void OnRead(beast::error_code ec) {
    if (ec == http::error::end_of_stream) {
      stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
      return;
    }
    if (ec) return;
    http::request<http::string_body> req = parser_->release();
    if (websocket::is_upgrade(req)) {
      if (req.target() != "/ws") return Reply(Simple(req, http::status::not_found, "no WebSocket endpoint here\n"));
      // Origin: a browser page must come from this very server (bots send none).
      auto origin = req[http::field::origin];
      if (!origin.empty() && origin != "http://" + std::string(req[http::field::host]) &&
          origin != "https://" + std::string(req[http::field::host]))
        return Reply(Simple(req, http::status::forbidden, "origin not allowed\n"));
      if (!server_.AdmitConnection(ip_))
        return Reply(Simple(req, http::status::service_unavailable, "too many connections\n"));
      stream_.expires_never();
      const uint64_t id = server_.next_conn_id.fetch_add(1);
      auto conn = std::make_shared<WsConnection>(server_, stream_.release_socket(), ip_, id);
      {
        std::lock_guard<std::mutex> lock(server_.conn_mu);
        server_.connections[id] = conn;
      }
      conn->Run(std::move(req));
      return;
    }
    Reply(Handle(req));
  }

  using Response = http::response<http::string_body>;

  static Response Simple(const http::request<http::string_body>& req, http::status status,
                         std::string body, const char* type = "text/plain; charset=utf-8") {
    Response res{status, req.version()};
    res.set(http::field::server, "goat-overcooked");
    res.set(http::field::content_type, type);
    res.set(http::field::cache_control, "no-store");
    res.set("X-Content-Type-Options", "nosniff");
    res.keep_alive(req.keep_alive());
    res.body() = std::move(body);
    res.prepare_payload();
    return res;
  }

  Response File(const http::request<http::string_body>& req, const std::filesystem::path& path) {
    std::string body;
    if (!ReadFile(path, &body)) return Simple(req, http::status::not_found, "not found\n");
    Response res = Simple(req, http::status::ok, std::move(body), MimeType(path.string()));
    if (req.method() == http::verb::head) res.body().clear();
    return res;
  }

  Response Handle(const http::request<http::string_body>& req) {
    if (req.method() != http::verb::get && req.method() != http::verb::head)
      return Simple(req, http::status::method_not_allowed, "only GET and HEAD\n");
    std::string target(req.target());
    if (auto q = target.find('?'); q != std::string::npos) target.resize(q);
    namespace fs = std::filesystem;
    const fs::path root = server_.static_dir;
    if (target == "/healthz") {
      nlohmann::json j = {{"status", "ok"},
                          {"games", server_.lobby->num_games()},
                          {"connections", server_.metrics.connections.load()}};
      return Simple(req, http::status::ok, j.dump() + "\n", "application/json");
    }
    if (target == "/" || target == "/index.html") return File(req, root / "index.html");
    if (target == "/play") {
      if (!server_.config.free_play) return Simple(req, http::status::not_found, "free play is off\n");
      return File(req, root / "play.html");
    }
    if (target == "/replay") return File(req, root / "replay.html");
    if (target == "/api/lobby") return Simple(req, http::status::ok, server_.lobby->LobbyJson(), "application/json");
    if (target == "/api/replays") {
      nlohmann::json list = nlohmann::json::array();
      std::error_code ec;
      std::vector<std::string> names;
      for (const auto& e : fs::directory_iterator(server_.config.replays_dir, ec)) {
        std::string n = e.path().filename().string();
        if (n.size() > 6 && n.compare(n.size() - 6, 6, ".jsonl") == 0 && n[0] != '.') names.push_back(n);
      }
      std::sort(names.rbegin(), names.rend());
      if (names.size() > 200) names.resize(200);
      for (auto& n : names) list.push_back(n);
      return Simple(req, http::status::ok, list.dump(), "application/json");
    }
    if (target.rfind("/replays/", 0) == 0) {
      std::string name = target.substr(9);
      if (!SafeRelativePath(name) || name.find('/') != std::string::npos)
        return Simple(req, http::status::bad_request, "bad replay name\n");
      return File(req, fs::path(server_.config.replays_dir) / name);
    }
    if (target.rfind("/static/", 0) == 0) {
      std::string rel = target.substr(8);
      if (!SafeRelativePath(rel)) return Simple(req, http::status::bad_request, "bad path\n");
      return File(req, root / rel);
    }
    return Simple(req, http::status::not_found, "not found\n");
  }

  void Reply(Response res) {
    auto sp = std::make_shared<Response>(std::move(res));
    http::async_write(stream_, *sp, [self = shared_from_this(), sp](beast::error_code ec, size_t) {
      if (ec || !sp->keep_alive()) {
        beast::error_code ignored;
        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
        return;
      }
      self->DoRead();
    });
  }

  Server::Impl& server_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  std::string ip_;
};

void Server::Impl::DoAccept() {
  acceptor.async_accept(asio::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted || !acceptor.is_open()) return;
    if (!ec) std::make_shared<HttpSession>(*this, std::move(socket))->Run();
    DoAccept();
  });
}

bool Server::Impl::AdmitConnection(const std::string& ip) {
  std::lock_guard<std::mutex> lock(conn_mu);
  if (shut_down || num_connections >= config.max_connections) return false;
  if (per_ip[ip] >= config.max_connections_per_ip) return false;
  ++per_ip[ip];
  ++num_connections;
  return true;
}

void Server::Impl::ReleaseConnection(const std::string& ip, uint64_t id) {
  std::lock_guard<std::mutex> lock(conn_mu);
  if (--per_ip[ip] <= 0) per_ip.erase(ip);
  --num_connections;
  connections.erase(id);
}

void Server::Impl::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(conn_mu);
    if (shut_down) return;
    shut_down = true;
  }
  asio::post(ioc, [this] {
    beast::error_code ec;
    acceptor.close(ec);
  });
  lobby->EndAll("server_shutdown");
  for (int i = 0; i < 200 && lobby->num_games() > 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  std::vector<std::shared_ptr<WsConnection>> open;
  {
    std::lock_guard<std::mutex> lock(conn_mu);
    for (auto& [id, weak] : connections)
      if (auto c = weak.lock()) open.push_back(c);
  }
  for (auto& c : open) c->Close(kCloseGoingAway, "server shutting down");
  open.clear();
  for (int i = 0; i < 300; ++i) {
    {
      std::lock_guard<std::mutex> lock(conn_mu);
      if (num_connections <= 0) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  lobby->replays().Flush();
  work.reset();
  ioc.stop();
  for (auto& t : threads)
    if (t.joinable()) t.join();
  threads.clear();
}

Server::Server(ServerConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}

Server::~Server() {
  if (!impl_->threads.empty()) impl_->Shutdown();
}

int Server::Start() {
  Impl& s = *impl_;
  beast::error_code ec;
  auto address = asio::ip::make_address(s.config.host, ec);
  if (ec) throw InputError("--host: '" + s.config.host + "' is not an IP address");
  tcp::endpoint ep(address, static_cast<unsigned short>(s.config.port));
  s.acceptor.open(ep.protocol(), ec);
  if (!ec) s.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) s.acceptor.bind(ep, ec);
  if (!ec) s.acceptor.listen(asio::socket_base::max_listen_connections, ec);
  if (ec)
    throw InputError("cannot listen on " + s.config.host + ":" + std::to_string(s.config.port) +
                     ": " + ec.message());
  s.port = s.acceptor.local_endpoint().port();
  s.work.emplace(asio::make_work_guard(s.ioc));
  s.DoAccept();
  int n = s.config.threads > 0 ? s.config.threads
                               : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  for (int i = 0; i < n; ++i) s.threads.emplace_back([&s] { s.ioc.run(); });
  return s.port;
}

void Server::Stop() {
  std::lock_guard<std::mutex> lock(impl_->stop_mu);
  impl_->stop_requested = true;
  impl_->stop_cv.notify_all();
}

void Server::Wait(bool handle_signals) {
  Impl& s = *impl_;
  std::optional<asio::signal_set> signals;
  if (handle_signals) {
    signals.emplace(s.ioc, SIGINT, SIGTERM);
    signals->async_wait([this](beast::error_code ec, int) {
      if (!ec) Stop();
    });
  }
  {
    std::unique_lock<std::mutex> lock(s.stop_mu);
    s.stop_cv.wait(lock, [&] { return s.stop_requested; });
  }
  if (signals) {
    beast::error_code ec;
    signals->cancel(ec);
  }
  s.Shutdown();
}

int Server::port() const { return impl_->port; }
Metrics& Server::metrics() { return impl_->metrics; }
Lobby& Server::lobby() { return *impl_->lobby; }
const ServerConfig& Server::config() const { return impl_->config; }

}  // namespace goat::server
