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

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include "game/check.h"
#include "server/core/limits.h"
#include "server/core/lobby.h"
#include "server/core/log.h"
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

// `root / rel` as a regular file whose real path (symlinks resolved) lies inside root's real
// path; empty otherwise.
std::string ContainedFile(const std::filesystem::path& root, const std::string& rel) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path real_root = fs::canonical(root, ec);
  if (ec) return {};
  const fs::path real = fs::canonical(root / rel, ec);
  if (ec || !fs::is_regular_file(real, ec)) return {};
  const std::string r = real_root.string() + "/";
  const std::string f = real.string();
  if (f.compare(0, r.size(), r) != 0) return {};
  return f;
}

bool StartsWith(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }

// The key a client's budgets are counted under: an IPv4 address (also when it arrives IPv4-mapped
// in IPv6), or an IPv6 address's /64 network (one subscriber's usual allocation).
std::string AddressKey(const asio::ip::address& a) {
  if (a.is_v4()) return a.to_string();
  const asio::ip::address_v6 v6 = a.to_v6();
  if (v6.is_v4_mapped()) return asio::ip::make_address_v4(asio::ip::v4_mapped, v6).to_string();
  auto bytes = v6.to_bytes();
  for (size_t i = 8; i < bytes.size(); ++i) bytes[i] = 0;
  return asio::ip::address_v6(bytes).to_string() + "/64";
}

std::string Lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// The client address behind trusted proxies: the right-most X-Forwarded-For entry that is not a
// trusted proxy itself; empty when the header is absent or malformed.
std::string ForwardedFor(std::string_view header, const std::vector<std::string>& trusted) {
  std::vector<std::string> hops;
  std::string cur;
  for (char c : header) {
    if (c == ',') {
      hops.push_back(cur);
      cur.clear();
    } else if (c != ' ' && c != '\t') {
      cur += c;
    }
  }
  hops.push_back(cur);
  for (auto it = hops.rbegin(); it != hops.rend(); ++it) {
    beast::error_code ec;
    auto a = asio::ip::make_address(*it, ec);
    if (ec) return {};
    const std::string norm = AddressKey(a);
    if (std::find(trusted.begin(), trusted.end(), norm) == trusted.end()) return norm;
  }
  return {};
}

}  // namespace

// Sits between Beast's WebSocket stream and the TCP stream and marks client text frames as binary
// (the opcode is in the frame's unmasked first byte), so Beast does not check UTF-8 itself: its
// check closes the connection with 1007 before the server could say why. It remembers, per
// message, whether the client sent it as text; WsConnection checks the UTF-8 of each (at most
// 4 KiB) text message and answers invalid UTF-8 with an `error`, then 1007.
class TextFrameStream {
 public:
  using executor_type = beast::tcp_stream::executor_type;
  using next_layer_type = beast::tcp_stream;
  explicit TextFrameStream(tcp::socket socket) : next_(std::move(socket)) {}
  executor_type get_executor() noexcept { return next_.get_executor(); }
  next_layer_type& next_layer() noexcept { return next_; }
  const next_layer_type& next_layer() const noexcept { return next_; }

  template <class MutableBuffers, class Handler>
  void async_read_some(const MutableBuffers& buffers, Handler&& handler) {
    auto ex = asio::get_associated_executor(handler, next_.get_executor());
    next_.async_read_some(buffers, asio::bind_executor(ex, [this, buffers, h = std::forward<Handler>(handler)](
                                                               beast::error_code ec, std::size_t n) mutable {
      if (n > 0) Scan(buffers, n);
      std::move(h)(ec, n);
    }));
  }
  template <class ConstBuffers, class Handler>
  void async_write_some(const ConstBuffers& buffers, Handler&& handler) {
    next_.async_write_some(buffers, std::forward<Handler>(handler));
  }

  // Whether the oldest message not yet taken was sent as text; drops it.
  bool TakeMessageWasText() {
    if (was_text_.empty()) return false;
    const bool t = was_text_.front();
    was_text_.pop_front();
    return t;
  }

 private:
  enum class State { kByte0, kByte1, kLength, kMask, kPayload };

  template <class MutableBuffers>
  void Scan(const MutableBuffers& buffers, std::size_t n) {
    for (auto b : beast::buffers_range_ref(buffers)) {
      auto* p = static_cast<unsigned char*>(b.data());
      const std::size_t len = std::min(n, b.size());
      n -= len;
      for (std::size_t i = 0; i < len; ++i) {
        unsigned char& c = p[i];
        switch (state_) {
          case State::kByte0: {
            const int opcode = c & 0x0f;
            if (opcode == 1) c = static_cast<unsigned char>((c & 0xf0) | 2);  // text -> binary
            if (opcode == 1 || opcode == 2) was_text_.push_back(opcode == 1);
            state_ = State::kByte1;
            break;
          }
          case State::kByte1:
            masked_ = (c & 0x80) != 0;
            remaining_ = c & 0x7f;
            length_bytes_ = remaining_ == 126 ? 2 : remaining_ == 127 ? 8 : 0;
            if (length_bytes_) remaining_ = 0;
            state_ = length_bytes_ ? State::kLength : AfterLength();
            break;
          case State::kLength:
            remaining_ = (remaining_ << 8) | c;
            if (--length_bytes_ == 0) state_ = AfterLength();
            break;
          case State::kMask:
            if (--mask_left_ == 0) state_ = remaining_ ? State::kPayload : State::kByte0;
            break;
          case State::kPayload: {
            // Skip the rest of this frame's payload within the buffer at once.
            const std::size_t skip = static_cast<std::size_t>(std::min<uint64_t>(remaining_, len - i));
            remaining_ -= skip;
            i += skip - 1;
            if (remaining_ == 0) state_ = State::kByte0;
            break;
          }
        }
      }
      if (n == 0) break;
    }
  }
  State AfterLength() {
    if (masked_) {
      mask_left_ = 4;
      return State::kMask;
    }
    return remaining_ ? State::kPayload : State::kByte0;
  }

  beast::tcp_stream next_;
  State state_ = State::kByte0;
  bool masked_ = false;
  int length_bytes_ = 0;
  int mask_left_ = 0;
  uint64_t remaining_ = 0;
  std::deque<bool> was_text_;
};

void teardown(beast::role_type role, TextFrameStream& s, beast::error_code& ec) {
  using beast::websocket::teardown;
  teardown(role, s.next_layer().socket(), ec);
}
template <class Handler>
void async_teardown(beast::role_type role, TextFrameStream& s, Handler&& handler) {
  using beast::websocket::async_teardown;
  async_teardown(role, s.next_layer().socket(), std::forward<Handler>(handler));
}

// Whether `s` is well-formed UTF-8 (no overlongs, surrogates or code points past U+10FFFF).
bool ValidUtf8(std::string_view s) {
  size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    int n;
    uint32_t cp;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xe0) == 0xc0) {
      n = 1;
      cp = c & 0x1f;
    } else if ((c & 0xf0) == 0xe0) {
      n = 2;
      cp = c & 0x0f;
    } else if ((c & 0xf8) == 0xf0) {
      n = 3;
      cp = c & 0x07;
    } else {
      return false;
    }
    if (i + n >= s.size()) return false;
    for (int k = 1; k <= n; ++k) {
      const auto d = static_cast<unsigned char>(s[i + k]);
      if ((d & 0xc0) != 0x80) return false;
      cp = (cp << 6) | (d & 0x3f);
    }
    static const uint32_t kMin[] = {0, 0x80, 0x800, 0x10000};
    if (cp < kMin[n] || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return false;
    i += n + 1;
  }
  return true;
}

class WsConnection;

struct Server::Impl {
  Impl(ServerConfig c, AgentFactory agents)
      : config(std::move(c)), static_dir(FindStaticDir(config.static_dir)), acceptor(ioc) {
    lobby = std::make_unique<Lobby>(
        config,
        [this](std::function<void()> on_timer) -> std::shared_ptr<GameHost> {
          return std::make_shared<AsioHost>(ioc, std::move(on_timer));
        },
        [] { return Clock::now(); }, &metrics, std::move(agents));
    AddBuiltInRoutes();
  }

  std::string MetricsJson() const {
    const Metrics& m = metrics;
    auto& r = lobby->replays();
    nlohmann::json j = {
        {"games_live", m.games_live.load()},
        {"games_started", m.games_started.load()},
        {"games_finished", m.games_finished.load()},
        {"connections", m.connections.load()},
        {"ticks", m.ticks.load()},
        {"tick_lateness_ms", {{"p50", m.tick_lateness.Quantile(0.5)}, {"p99", m.tick_lateness.Quantile(0.99)},
                              {"max", m.tick_lateness.max_ms()}}},
        {"agent_deadline_misses", m.agent_deadline_misses.load()},
        {"dropped_inputs", m.dropped_inputs.load()},
        {"protocol_errors", m.protocol_errors.load()},
        {"refused", {{"connections", m.refused_connections.load()}, {"games", m.refused_games.load()},
                     {"auth", m.refused_auth.load()}, {"rate_limited", m.rate_limited.load()},
                     {"hello_timeouts", m.hello_timeouts.load()}, {"http_errors", m.http_errors.load()},
                     {"accept_backoffs", m.accept_backoffs.load()}, {"budget_waits", m.budget_waits.load()},
                     {"games_expired", m.games_expired.load()},
                     {"store_waits", m.store_waits.load()}}},
        {"replays", {{"written", r.written()}, {"failed", r.failed()}, {"bytes", r.bytes()},
                     {"quota_hits", r.quota_hits()}}}};
    return j.dump();
  }
  // The built-in routes: health, pages, lobby data, replays, admin metrics, static files.
  void AddBuiltInRoutes();

  void DoAccept();
  // Takes a connection slot for `ip` (a plain HTTP or WebSocket connection alike); `per_ip`
  // false: only the global cap (a trusted proxy, whose clients are counted once known).
  bool AdmitConnection(const std::string& ip, bool per_ip);
  void ReleaseConnection(const std::string& ip, bool per_ip);
  // Moves a slot from the proxy to the forwarded client address; false when that address is
  // at its cap (the slot is then released).
  bool RekeyConnection(const std::string& to);
  void ReleasePerIp(const std::string& ip);
  void Forget(uint64_t id);
  bool IsTrustedProxy(const std::string& ip) const {
    return std::find(config.trusted_proxies.begin(), config.trusted_proxies.end(), ip) !=
           config.trusted_proxies.end();
  }
  bool OriginAllowed(std::string_view origin) const {
    return std::find(origins.begin(), origins.end(), origin) != origins.end();
  }
  // Admin routes: the bearer token, compared in constant time; failures are counted per
  // address and an address with 10 failures in a minute is refused for the rest of it.
  enum class Auth { kOk, kNoToken, kDenied, kLocked };
  Auth CheckAdmin(std::string_view authorization, const std::string& ip);
  void Shutdown();

  ServerConfig config;
  std::string static_dir;
  Metrics metrics;
  // Declared before the io_context: handlers it still holds when it is destroyed may release
  // connection slots.
  std::mutex conn_mu;
  std::map<std::string, int> per_ip;
  std::map<uint64_t, std::weak_ptr<WsConnection>> connections;
  int num_connections = 0;
  int max_connections = 0;  // config.max_connections, bounded by the descriptor limit
  std::atomic<uint64_t> next_conn_id{1};  // internal keys only; clients see RandomHex128 ids
  std::vector<std::string> origins;
  TimePoint last_backoff_log{};
  std::mutex auth_mu;
  std::map<std::string, std::pair<TimePoint, int>> auth_failures;
  asio::io_context ioc;
  std::optional<asio::steady_timer> accept_backoff;
  std::optional<asio::executor_work_guard<asio::io_context::executor_type>> work;
  tcp::acceptor acceptor;
  std::vector<std::thread> threads;
  std::unique_ptr<Lobby> lobby;
  RouteTable routes;
  int port = 0;


  std::mutex stop_mu;
  std::condition_variable stop_cv;
  bool stop_requested = false;
  bool shut_down = false;
};

// One connection's place under the caps; released when the last owner goes.
class ConnSlot {
 public:
  // proxied: the peer is a trusted proxy; its clients are counted per address once each request
  // names them (Rekey).
  ConnSlot(Server::Impl& server, std::string ip, bool proxied)
      : server_(server), ip_(std::move(ip)), counted_(!proxied), proxied_(proxied) {}
  ~ConnSlot() { server_.ReleaseConnection(ip_, counted_); }
  ConnSlot(const ConnSlot&) = delete;
  ConnSlot& operator=(const ConnSlot&) = delete;
  const std::string& ip() const { return ip_; }
  bool proxied() const { return proxied_; }
  // Behind a trusted proxy: count the connection against the forwarded address of the current
  // request (a proxy may reuse one upstream connection for several clients).
  bool Rekey(const std::string& to) {
    if (!proxied_ || to.empty()) return true;
    if (counted_ && to == ip_) return true;
    if (!server_.RekeyConnection(to)) return false;
    if (counted_) server_.ReleasePerIp(ip_);
    ip_ = to;
    counted_ = true;
    return true;
  }

 private:
  Server::Impl& server_;
  std::string ip_;
  bool counted_;
  bool proxied_;
};

// One WebSocket connection: read loop, bounded send queue, close handshake.
class WsConnection final : public Connection, public std::enable_shared_from_this<WsConnection> {
 public:
  WsConnection(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot, uint64_t id)
      : server_(server),
        ws_(std::move(socket)),
        slot_(std::move(slot)),
        ip_(slot_->ip()),
        id_(id),
        public_id_(RandomHex128()),
        log_id_(RandomHex128().substr(0, 8)),
        hello_timer_(ws_.get_executor()) {}
  ~WsConnection() override { server_.metrics.connections.fetch_sub(1, std::memory_order_relaxed); }

  void Run(http::request<http::string_body> req) {
    server_.metrics.connections.fetch_add(1, std::memory_order_relaxed);
    websocket::stream_base::timeout t{};
    t.handshake_timeout = std::chrono::seconds(10);
    t.idle_timeout = std::chrono::seconds(15);  // Beast pings after 7.5 s of silence
    t.keep_alive_pings = true;
    ws_.set_option(t);
    // Messages are read in pieces of at most the protocol's limit (plus one byte, to see that a
    // message is too big), so a connection never holds more than 4 KiB of input. Beast's own
    // limit is off (0) so that every oversized message gets an `error` before the 1009.
    ws_.read_message_max(0);
    ws_.auto_fragment(false);
    // WebSocket-level pings are answered by Beast; more than 20 in a second close the connection.
    ws_.control_callback([this](websocket::frame_type kind, beast::string_view) {
      if (kind != websocket::frame_type::ping) return;
      const TimePoint now = Clock::now();
      if (now - ping_window_ > std::chrono::seconds(1)) {
        ping_window_ = now;
        pings_ = 0;
      }
      if (++pings_ == 21) {
        server_.metrics.rate_limited.fetch_add(1, std::memory_order_relaxed);
        log::Limited(log::Level::kWarn, "refused", ip_, {{"what", "ws_pings"}, {"why", "more than 20 pings a second"}, {"address", ip_}});
        Close(kClosePolicy, "too many pings");
      }
    });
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
    session_ = std::make_unique<Session>(*server_.lobby, weak_from_this(), public_id_, ip_);
    log::Limited(log::Level::kInfo, "connection_open", ip_, {{"address", ip_}, {"conn", log_id_}}, 5);
    hello_timer_.expires_after(std::chrono::milliseconds(server_.config.hello_timeout_ms));
    hello_timer_.async_wait([self = shared_from_this()](beast::error_code tec) {
      if (tec || self->gone_ || !self->session_) return;
      if (!self->session_->hello_received()) {
        self->close_reason_ = "hello_timeout";
        self->session_->OnHelloTimeout();
        return;
      }
      self->CheckIdle();
    });
    DoRead();
  }

  // A connection in no game that sends nothing for idle_timeout_s is closed (checked every 10 s).
  void CheckIdle() {
    if (gone_ || !session_) return;
    if (session_->Idle(Clock::now(), std::chrono::seconds(server_.config.idle_timeout_s))) {
      close_reason_ = "idle";
      Close(kCloseNormal, "idle without a game");
      return;
    }
    hello_timer_.expires_after(std::chrono::seconds(std::min(10, server_.config.idle_timeout_s)));
    hello_timer_.async_wait([self = shared_from_this()](beast::error_code tec) {
      if (!tec) self->CheckIdle();
    });
  }

  void DoRead() {
    const size_t room = kMaxClientFrameBytes + 1 - std::min(buffer_.size(), kMaxClientFrameBytes + 1);
    ws_.async_read_some(buffer_, std::max<size_t>(room, 1),
                        [self = shared_from_this()](beast::error_code ec, size_t) { self->OnRead(ec); });
  }

  void OnRead(beast::error_code ec) {
    if (ec) {
      // invalid UTF-8 (1007) and Beast's own size limit (1009) close the connection in Beast.
      if (close_reason_.empty()) close_reason_ = ec.message();
      return Gone();
    }
    if (buffer_.size() > kMaxClientFrameBytes) {
      close_reason_ = "frame_too_big";
      session_->OnTooBig();
      return;
    }
    if (!ws_.is_message_done()) return DoRead();
    auto data = buffer_.data();
    const std::string_view text(static_cast<const char*>(data.data()), buffer_.size());
    if (!ws_.next_layer().TakeMessageWasText()) {
      close_reason_ = "binary_frame";
      session_->OnBinary();
    } else if (!ValidUtf8(text)) {
      close_reason_ = "invalid_utf8";
      session_->OnInvalidUtf8();
    } else {
      session_->OnText(text);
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
      close_reason_ = "send_queue_full";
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
    beast::error_code ignored;
    hello_timer_.cancel();
    if (session_) {
      log::Limited(log::Level::kInfo, "connection_close", ip_, {{"address", ip_}, {"conn", log_id_},
                                     {"reason", close_reason_.empty() ? "closed" : close_reason_}}, 5);
      session_->OnClosed();
    }
    server_.Forget(id_);
    slot_.reset();
  }

  static constexpr int kMaxPendingControl = 512;
  Server::Impl& server_;
  websocket::stream<TextFrameStream> ws_;
  beast::flat_buffer buffer_;
  http::request<http::string_body> req_;
  std::unique_ptr<ConnSlot> slot_;
  std::string ip_;
  uint64_t id_;
  std::string public_id_;
  std::string log_id_;  // names the connection in the log only (not linkable to its player id)
  asio::steady_timer hello_timer_;
  std::string close_reason_;
  TimePoint ping_window_{};
  int pings_ = 0;
  std::unique_ptr<Session> session_;
  std::deque<Item> queue_;
  Item inflight_;
  int pending_control_ = 0;
  bool writing_ = false;
  bool closing_ = false;
  bool gone_ = false;
};

// Plain HTTP: static files, health, lobby data, replays, admin metrics; upgrades /ws to a
// WsConnection. Each request must arrive whole within http_timeout_ms (slowloris); framing errors
// get 400 and the connection is closed (never a silently served next request).
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot)
      : server_(server), stream_(std::move(socket)), slot_(std::move(slot)) {}

  void Run() {
    log::Limited(log::Level::kDebug, "http_open", slot_->ip(), {{"address", slot_->ip()}}, 5);
    DoRead();
  }
  ~HttpSession() {
    if (slot_) log::Limited(log::Level::kDebug, "http_close", slot_->ip(), {{"address", slot_->ip()}, {"requests", requests_}}, 5);
  }

 private:
  using Request = http::request<http::string_body>;
  using Response = http::response<http::string_body>;
  using FileResponse = http::response<http::file_body>;

  void DoRead() {
    parser_.emplace();
    parser_->body_limit(16 * 1024);
    parser_->header_limit(16 * 1024);
    stream_.expires_after(std::chrono::milliseconds(server_.config.http_timeout_ms));
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, size_t) { self->OnRead(ec); });
  }

  void OnRead(beast::error_code ec) {
    if (ec == http::error::end_of_stream || ec == beast::error::timeout ||
        ec == asio::error::operation_aborted || ec == asio::error::connection_reset ||
        ec == asio::error::eof) {
      beast::error_code ignored;
      stream_.socket().shutdown(tcp::socket::shutdown_both, ignored);
      return;
    }
    if (ec) {
      server_.metrics.http_errors.fetch_add(1, std::memory_order_relaxed);
      log::Limited(log::Level::kInfo, "http_bad_request", slot_->ip(), {{"address", slot_->ip()}, {"error", ec.message()}});
      return Reply(Simple(11, false, http::status::bad_request, "bad request: " + ec.message() + "\n"));
    }
    Request req = parser_->release();
    // At most 30 requests a second per connection (60 at once): a pipelining client cannot keep
    // the I/O threads busy.
    {
      const TimePoint now = Clock::now();
      if (last_request_ != TimePoint{})
        request_tokens_ = std::min(60.0, request_tokens_ + 30.0 * std::chrono::duration<double>(now - last_request_).count());
      last_request_ = now;
      if (request_tokens_ < 1) {
        server_.metrics.rate_limited.fetch_add(1, std::memory_order_relaxed);
        log::Limited(log::Level::kInfo, "rate_limited", slot_->ip(), {{"what", "http"}, {"address", slot_->ip()}});
        return Reply(Simple(req.version(), false, http::status::too_many_requests, "too many requests\n"));
      }
      request_tokens_ -= 1;
      ++requests_;
    }
    // Request smuggling: only "chunked" as a transfer coding, and never with a Content-Length.
    auto te = req[http::field::transfer_encoding];
    if (!te.empty() && (Lower(te) != "chunked" || req.count(http::field::content_length) > 0)) {
      server_.metrics.http_errors.fetch_add(1, std::memory_order_relaxed);
      log::Limited(log::Level::kInfo, "http_bad_request", slot_->ip(), {{"address", slot_->ip()}, {"error", "transfer coding"}});
      return Reply(Simple(req.version(), false, http::status::bad_request,
                          "unsupported transfer coding\n"));
    }
    if (slot_->proxied()) {
      // From a trusted proxy: the client is the forwarded address of this request.
      const std::string client = ForwardedFor(req["X-Forwarded-For"], server_.config.trusted_proxies);
      if (client.empty() || !slot_->Rekey(client)) {
        server_.metrics.refused_connections.fetch_add(1, std::memory_order_relaxed);
        return Reply(Simple(req.version(), false, http::status::service_unavailable,
                            client.empty() ? "no usable X-Forwarded-For\n" : "too many connections\n"));
      }
    }
    if (websocket::is_upgrade(req)) {
      if (req.target() != "/ws")
        return Reply(Simple(req.version(), false, http::status::not_found, "no WebSocket endpoint here\n"));
      // Origin: a browser page must come from one of the configured origins (bots send none).
      auto origin = req[http::field::origin];
      if (!origin.empty() && !server_.OriginAllowed(origin)) {
        log::Limited(log::Level::kWarn, "refused", slot_->ip(), {{"what", "websocket"}, {"why", "origin"},
                              {"origin", std::string(origin.substr(0, 100))},
                              {"address", slot_->ip()}});
        return Reply(Simple(req.version(), false, http::status::forbidden, "origin not allowed\n"));
      }
      stream_.expires_never();
      const uint64_t id = server_.next_conn_id.fetch_add(1);
      auto conn = std::make_shared<WsConnection>(server_, stream_.release_socket(), std::move(slot_), id);
      {
        std::lock_guard<std::mutex> lock(server_.conn_mu);
        server_.connections[id] = conn;
      }
      conn->Run(std::move(req));
      return;
    }
    Handle(req);
  }

  static void SecurityHeaders(http::fields& f) {
    f.set(http::field::server, "goat-overcooked");
    f.set("X-Content-Type-Options", "nosniff");
    f.set("X-Frame-Options", "DENY");
    f.set("Referrer-Policy", "no-referrer");
    f.set("Content-Security-Policy",
          "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
          "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
          "frame-ancestors 'none'");
  }

  static Response Simple(unsigned version, bool keep_alive, http::status status, std::string body,
                         const char* type = "text/plain; charset=utf-8") {
    Response res{status, version};
    SecurityHeaders(res);
    res.set(http::field::content_type, type);
    res.set(http::field::cache_control, "no-store");
    res.keep_alive(keep_alive);
    res.body() = std::move(body);
    res.prepare_payload();
    return res;
  }
  static Response Simple(const Request& req, http::status status, std::string body,
                         const char* type = "text/plain; charset=utf-8") {
    Response res = Simple(req.version(), req.keep_alive(), status, std::move(body), type);
    if (req.method() == http::verb::head) {  // the headers of a GET, and no body
      const auto n = res.body().size();
      res.body().clear();
      res.content_length(n);
    }
    return res;
  }

  // Streams a file from disk (never read whole into memory); `rel` must stay inside `root`
  // with every symlink resolved.
  void File(unsigned version, bool keep_alive, bool head, const std::filesystem::path& root,
            const std::string& rel) {
    const std::string path = ContainedFile(root, rel);
    if (path.empty()) return Reply(Simple(version, keep_alive, http::status::not_found, "not found\n"));
    beast::error_code ec;
    http::file_body::value_type body;
    body.open(path.c_str(), beast::file_mode::scan, ec);
    if (ec) return Reply(Simple(version, keep_alive, http::status::not_found, "not found\n"));
    const auto size = body.size();
    if (head) {
      Response h{http::status::ok, version};
      SecurityHeaders(h);
      h.set(http::field::content_type, MimeType(path));
      h.keep_alive(keep_alive);
      h.content_length(size);
      return Reply(std::move(h), /*head=*/true);
    }
    FileResponse res{std::piecewise_construct, std::make_tuple(std::move(body)),
                     std::make_tuple(http::status::ok, version)};
    SecurityHeaders(res);
    res.set(http::field::content_type, MimeType(path));
    res.set(http::field::cache_control, "no-store");
    res.keep_alive(keep_alive);
    res.content_length(size);
    Reply(std::move(res));
  }

  // Admin routes: the bearer token, else 401 (404 when the server has no admin token, 429 after
  // too many failures); `kAdminUnlessFreePlay` routes are public while free play is on.
  bool Authorized(const Request& req, RouteAuth auth) {
    if (auth == RouteAuth::kPublic || (auth == RouteAuth::kAdminUnlessFreePlay && server_.config.free_play))
      return true;
    switch (server_.CheckAdmin(req[http::field::authorization], slot_->ip())) {
      case Server::Impl::Auth::kOk:
        return true;
      case Server::Impl::Auth::kNoToken:
        Reply(Simple(req, http::status::not_found, "not found\n"));
        return false;
      case Server::Impl::Auth::kLocked:
        Reply(Simple(req, http::status::too_many_requests, "too many failed attempts; wait a minute\n"));
        return false;
      case Server::Impl::Auth::kDenied: {
        Response r = Simple(req, http::status::unauthorized, "the admin token is required\n");
        r.set(http::field::www_authenticate, "Bearer");
        Reply(std::move(r));
        return false;
      }
    }
    return false;
  }

  // Dispatches through the server's route table (server/core/http.h).
  void Handle(const Request& req) {
    head_ = req.method() == http::verb::head;
    const auto method = req.method();
    if (method != http::verb::get && method != http::verb::head && method != http::verb::post)
      return Reply(Simple(req, http::status::method_not_allowed, "only GET, HEAD and POST\n"));
    const std::string_view target(req.target());
    const size_t q = target.find('?');
    HttpRequest hr;
    hr.method = std::string(req.method_string());
    hr.path = std::string(target.substr(0, q));
    if (q != std::string_view::npos) hr.query = std::string(target.substr(q + 1));
    auto match = server_.routes.Find(hr.method, hr.path);
    if (!match.route) {
      if (match.path_known)
        return Reply(Simple(req, http::status::method_not_allowed, "method not allowed here\n"));
      return Reply(Simple(req, http::status::not_found, "not found\n"));
    }
    if (!Authorized(req, match.route->auth)) return;
    hr.params = std::move(match.params);
    for (const auto& f : req) hr.headers[Lower(f.name_string())] = std::string(f.value());
    hr.body = req.body();
    hr.address = slot_->ip();
    const unsigned version = req.version();
    const bool keep_alive = req.keep_alive();
    const bool head = head_;
    auto self = shared_from_this();
    match.route->handler(hr, [self, version, keep_alive, head](HttpResponse res) {
      asio::post(self->stream_.get_executor(), [self, version, keep_alive, head, res = std::move(res)]() mutable {
        self->Answer(version, keep_alive, head, std::move(res));
      });
    });
  }

  void Answer(unsigned version, bool keep_alive, bool head, HttpResponse res) {
    if (res.file) return File(version, keep_alive, head, res.file->first, res.file->second);
    Response r = Simple(version, keep_alive, static_cast<http::status>(res.status), std::move(res.body),
                        res.content_type.c_str());
    for (const auto& [name, value] : res.headers) r.insert(name, value);
    if (head) {
      const auto n = r.body().size();
      r.body().clear();
      r.content_length(n);
    }
    Reply(std::move(r));
  }


  template <class Body>
  void Reply(http::response<Body> res, bool head = false) {
    auto sp = std::make_shared<http::response<Body>>(std::move(res));
    auto done = [self = shared_from_this(), sp](beast::error_code ec, size_t) {
      if (ec || !sp->keep_alive()) {
        beast::error_code ignored;
        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
        return;
      }
      self->DoRead();
    };
    stream_.expires_after(std::chrono::seconds(60));  // a slow reader of a large replay
    if (head || head_) {
      head_ = false;
      auto sr = std::make_shared<http::response_serializer<Body>>(*sp);
      http::async_write_header(stream_, *sr, [sr, done](beast::error_code ec, size_t n) { done(ec, n); });
    } else {
      http::async_write(stream_, *sp, std::move(done));
    }
  }

  Server::Impl& server_;
  beast::tcp_stream stream_;
  std::unique_ptr<ConnSlot> slot_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  bool head_ = false;  // the request being answered is a HEAD: headers only
  double request_tokens_ = 60;
  TimePoint last_request_{};
  int requests_ = 0;
};

void Server::Impl::DoAccept() {
  acceptor.async_accept(asio::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted || !acceptor.is_open()) return;
    if (ec) {
      // Out of descriptors (or memory): back off instead of spinning on a ready listener.
      metrics.accept_backoffs.fetch_add(1, std::memory_order_relaxed);
      const TimePoint now = Clock::now();
      if (now - last_backoff_log > std::chrono::seconds(5)) {
        last_backoff_log = now;
        log::Error("accept_failed", {{"error", ec.message()}, {"backoff_ms", 100}});
      }
      accept_backoff->expires_after(std::chrono::milliseconds(100));
      accept_backoff->async_wait([this](beast::error_code e) {
        if (!e && acceptor.is_open()) DoAccept();
      });
      return;
    }
    beast::error_code ep_ec;
    auto ep = socket.remote_endpoint(ep_ec);
    const std::string ip = ep_ec ? "?" : AddressKey(ep.address());
    const bool proxied = IsTrustedProxy(ip);
    const bool count_ip = !proxied;
    if (!AdmitConnection(ip, count_ip)) {
      metrics.refused_connections.fetch_add(1, std::memory_order_relaxed);
      beast::error_code ignored;
      socket.close(ignored);  // at its cap: closed at once, costing nothing to keep
    } else {
      std::make_shared<HttpSession>(*this, std::move(socket), std::make_unique<ConnSlot>(*this, ip, proxied))->Run();
    }
    DoAccept();
  });
}

bool Server::Impl::AdmitConnection(const std::string& ip, bool count_ip) {
  std::lock_guard<std::mutex> lock(conn_mu);
  const char* why = nullptr;
  if (shut_down) why = "shutting down";
  else if (num_connections >= max_connections) why = "max_connections";
  else if (count_ip && per_ip[ip] >= config.max_connections_per_ip) why = "max_connections_per_ip";
  if (why) {
    // Logged at most once a second per address: an attack must not flood the log.
    static std::map<std::string, std::pair<TimePoint, int>> last;
    auto& [at, n] = last[ip];
    ++n;
    const TimePoint now = Clock::now();
    if (now - at >= std::chrono::seconds(1)) {
      log::Warn("refused", {{"what", "connection"}, {"why", why}, {"address", ip}, {"count", n}});
      at = now;
      n = 0;
    }
    if (last.size() > 4096) last.clear();
    return false;
  }
  if (count_ip) ++per_ip[ip];
  ++num_connections;
  return true;
}

void Server::Impl::ReleaseConnection(const std::string& ip, bool count_ip) {
  std::lock_guard<std::mutex> lock(conn_mu);
  if (count_ip && --per_ip[ip] <= 0) per_ip.erase(ip);
  --num_connections;
}

bool Server::Impl::RekeyConnection(const std::string& to) {
  std::lock_guard<std::mutex> lock(conn_mu);
  if (per_ip[to] >= config.max_connections_per_ip) {
    if (per_ip[to] == 0) per_ip.erase(to);
    return false;
  }
  ++per_ip[to];
  return true;
}

void Server::Impl::ReleasePerIp(const std::string& ip) {
  std::lock_guard<std::mutex> lock(conn_mu);
  if (--per_ip[ip] <= 0) per_ip.erase(ip);
}

void Server::Impl::Forget(uint64_t id) {
  std::lock_guard<std::mutex> lock(conn_mu);
  connections.erase(id);
}

Server::Impl::Auth Server::Impl::CheckAdmin(std::string_view authorization, const std::string& ip) {
  if (config.admin_token.empty()) return Auth::kNoToken;
  const TimePoint now = Clock::now();
  std::lock_guard<std::mutex> lock(auth_mu);
  auto& [window, fails] = auth_failures[ip];
  if (now - window > std::chrono::minutes(1)) {
    window = now;
    fails = 0;
  }
  if (fails >= 10) return Auth::kLocked;
  const std::string given = StartsWith(authorization, "Bearer ") ? std::string(authorization.substr(7)) : "";
  if (ConstantTimeEqual(given, config.admin_token)) return Auth::kOk;
  ++fails;
  metrics.refused_auth.fetch_add(1, std::memory_order_relaxed);
  log::Limited(log::Level::kWarn, "refused", ip, {{"what", "admin"}, {"why", "bad token"}, {"address", ip}, {"failures_this_minute", fails}});
  if (auth_failures.size() > 4096) auth_failures.clear();
  return Auth::kDenied;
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
  // Recorded games send game_over once their replay is durable: let that happen first.
  lobby->replays().Flush();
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

void Server::Impl::AddBuiltInRoutes() {
  using R = HttpResponse;
  routes.Get("/healthz", [](const HttpRequest&) { return R::Json(200, "{\"status\":\"ok\"}\n"); });
  routes.Get("/", [this](const HttpRequest&) { return R::File(static_dir, "index.html"); });
  routes.Get("/index.html", [this](const HttpRequest&) { return R::File(static_dir, "index.html"); });
  routes.Get("/play", [this](const HttpRequest&) {
    if (!config.free_play) return R::Text(404, "free play is off\n");
    return R::File(static_dir, "play.html");
  });
  routes.Get("/replay", [this](const HttpRequest&) { return R::File(static_dir, "replay.html"); });
  routes.Get("/instructions", [this](const HttpRequest&) { return R::File(static_dir, "instructions.html"); });
  routes.Get("/tutorial", [this](const HttpRequest&) {
    if (!config.free_play) return R::Text(404, "free play is off\n");
    return R::File(static_dir, "tutorial.html");
  });
  routes.Get("/api/lobby", [this](const HttpRequest&) { return R::Json(200, lobby->LobbyJson()); });
  routes.Get("/api/replays", [this](const HttpRequest&) {
    nlohmann::json list = nlohmann::json::array();
    for (const auto& s : lobby->replays().Summaries(200))
      list.push_back({{"name", s.name}, {"layout", s.layout}, {"title", LayoutTitle(s.layout)}, {"players", s.players},
                      {"steps", s.steps}, {"score", s.score}, {"reason", s.reason}, {"date", s.date}});
    return R::Json(200, list.dump());
  }, RouteAuth::kAdminUnlessFreePlay);
  routes.Get("/replays/*", [this](const HttpRequest& req) {
    const std::string& name = req.params.at("*");
    if (!SafeRelativePath(name) || name.find('/') != std::string::npos) return R::Text(400, "bad replay name\n");
    if (!lobby->replays().Has(name)) return R::Text(404, "not found\n");
    return R::File(config.replays_dir, name);
  }, RouteAuth::kAdminUnlessFreePlay);
  routes.Get("/api/admin/metrics", [this](const HttpRequest&) { return R::Json(200, MetricsJson()); },
             RouteAuth::kAdmin);
  routes.Get("/static/*", [this](const HttpRequest& req) {
    const std::string& rel = req.params.at("*");
    if (!SafeRelativePath(rel)) return R::Text(400, "bad path\n");
    return R::File(static_dir, rel);
  });
}

Server::Server(ServerConfig config, AgentFactory agents)
    : impl_(std::make_unique<Impl>(std::move(config), std::move(agents))) {}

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
  // Connections never outgrow the descriptors: keep 64 for replays, logs and the listener.
  rlimit nofile{};
  s.max_connections = s.config.max_connections;
  // Each connection may hold a second descriptor (a file being sent) and each recorded game one:
  // the cap leaves room for both, 64 more for the rest. The soft limit is raised to the hard one.
  if (getrlimit(RLIMIT_NOFILE, &nofile) == 0) {
    if (nofile.rlim_cur < nofile.rlim_max) {
      rlimit raised = nofile;
      raised.rlim_cur = nofile.rlim_max;
      if (setrlimit(RLIMIT_NOFILE, &raised) == 0) nofile = raised;
    }
    if (nofile.rlim_cur != RLIM_INFINITY) {
      const rlim_t spare = static_cast<rlim_t>(64 + s.config.max_games);
      const rlim_t fit = nofile.rlim_cur > spare + 32 ? (nofile.rlim_cur - spare) / 2 : 16;
      s.max_connections = static_cast<int>(std::min<rlim_t>(static_cast<rlim_t>(s.config.max_connections), fit));
    }
  }
  s.origins = s.config.allowed_origins;
  if (s.origins.empty()) {
    const std::string p = ":" + std::to_string(s.port);
    s.origins = {"http://127.0.0.1" + p, "http://localhost" + p, "http://[::1]" + p};
    if (!address.is_unspecified()) {
      const std::string h = address.is_v6() ? "[" + address.to_string() + "]" : address.to_string();
      s.origins.push_back("http://" + h + p);
    }
  }
  s.accept_backoff.emplace(s.ioc);
  s.work.emplace(asio::make_work_guard(s.ioc));
  log::Info("server_start", {{"address", s.config.host}, {"port", s.port},
                             {"free_play", s.config.free_play}, {"bots", s.config.bots},
                             {"max_connections", s.max_connections},
                             {"replays", s.config.replays_dir}});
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
RouteTable& Server::routes() { return impl_->routes; }
const ServerConfig& Server::config() const { return impl_->config; }

}  // namespace goat::server
