#include "server/net/http_session.h"

#include "server/net/http_util.h"
#include "server/net/ws_connection.h"

namespace goat::server {

namespace {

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
      StartWsConnection(server_, stream_.release_socket(), std::move(slot_), std::move(req));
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

}  // namespace

void StartHttpSession(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot) {
  std::make_shared<HttpSession>(server, std::move(socket), std::move(slot))->Run();
}

}  // namespace goat::server
