#include "server/net/ws_connection.h"

#include "server/net/http_util.h"
#include "server/net/text_frame_stream.h"

namespace goat::server {

namespace {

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

}  // namespace

void StartWsConnection(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot,
                       http::request<http::string_body> req) {
  const uint64_t id = server.next_conn_id.fetch_add(1);
  auto conn = std::make_shared<WsConnection>(server, std::move(socket), std::move(slot), id);
  {
    std::lock_guard<std::mutex> lock(server.conn_mu);
    server.connections[id] = conn;
  }
  conn->Run(std::move(req));
}

}  // namespace goat::server
