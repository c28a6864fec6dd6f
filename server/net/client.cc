#include "server/net/client.h"

#include <utility>  // Boost 1.74 asio/awaitable.hpp needs std::exchange

#include <boost/asio.hpp>
#include <boost/beast.hpp>

#include "game/check.h"

namespace goat::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

WsUrl ParseWsUrl(const std::string& url) {
  const std::string scheme = "ws://";
  if (url.rfind(scheme, 0) != 0) throw InputError("server URL '" + url + "' must start with ws://");
  std::string rest = url.substr(scheme.size());
  WsUrl u;
  size_t slash = rest.find('/');
  std::string hostport = slash == std::string::npos ? rest : rest.substr(0, slash);
  u.path = slash == std::string::npos ? "/ws" : rest.substr(slash);
  size_t colon = hostport.rfind(':');
  if (colon == std::string::npos) {
    u.host = hostport;
    u.port = "80";
  } else {
    u.host = hostport.substr(0, colon);
    u.port = hostport.substr(colon + 1);
  }
  if (u.host.empty()) throw InputError("server URL '" + url + "' has no host");
  if (u.port.empty() || u.port.find_first_not_of("0123456789") != std::string::npos ||
      std::stoul(u.port) > 65535)
    throw InputError("server URL '" + url + "' has a bad port");
  return u;
}

struct WsClient::Impl {
  asio::io_context ioc;
  websocket::stream<beast::tcp_stream> ws{ioc};
  beast::flat_buffer buffer;
  bool closed = false;
  bool connected = false;
  bool reading = false;
  bool read_done = false;
  beast::error_code read_ec;
  size_t read_n = 0;

  // Runs the io_context until `done` or the time-out; on time-out cancels and returns false.
  template <typename Start>
  bool RunFor(std::chrono::milliseconds timeout, bool& done, Start start) {
    done = false;
    ioc.restart();
    start();
    ioc.run_for(timeout);
    if (!done) {
      beast::get_lowest_layer(ws).cancel();
      ioc.restart();
      ioc.run_for(std::chrono::milliseconds(200));  // let the cancelled handler run
      return false;
    }
    return true;
  }
};

WsClient::WsClient() : impl_(std::make_unique<Impl>()) {}
WsClient::~WsClient() {
  if (impl_->connected && !impl_->closed) {
    try {
      Close();
    } catch (...) {
    }
  }
}

void WsClient::Connect(const std::string& url, std::chrono::milliseconds timeout,
                       const std::string& origin) {
  WsUrl u = ParseWsUrl(url);
  Impl& s = *impl_;
  tcp::resolver resolver(s.ioc);
  beast::error_code ec;
  auto results = resolver.resolve(u.host, u.port, ec);
  if (ec) throw InputError("cannot resolve " + u.host + ": " + ec.message());
  bool done = false;
  beast::error_code op_ec;
  beast::get_lowest_layer(s.ws).expires_after(timeout);
  s.RunFor(timeout + std::chrono::milliseconds(100), done, [&] {
    beast::get_lowest_layer(s.ws).async_connect(results, [&](beast::error_code e, const tcp::endpoint&) {
      op_ec = e;
      done = true;
    });
  });
  if (!done || op_ec)
    throw InputError("cannot connect to " + u.host + ":" + u.port + ": " +
                     (done ? op_ec.message() : std::string("timed out")));
  if (!origin.empty())
    s.ws.set_option(websocket::stream_base::decorator(
        [origin](websocket::request_type& req) { req.set(beast::http::field::origin, origin); }));
  s.RunFor(timeout, done, [&] {
    s.ws.async_handshake(u.host + ":" + u.port, u.path, [&](beast::error_code e) {
      op_ec = e;
      done = true;
    });
  });
  beast::get_lowest_layer(s.ws).expires_never();
  if (!done || op_ec)
    throw InputError("WebSocket handshake with " + url + " failed: " +
                     (done ? op_ec.message() : std::string("timed out")));
  s.ws.read_message_max(64 * 1024 * 1024);
  s.connected = true;
}

void WsClient::SendText(const std::string& text) {
  Impl& s = *impl_;
  if (s.closed) return;
  beast::error_code ec;
  s.ws.text(true);
  s.ws.write(asio::buffer(text), ec);
  if (ec) s.closed = true;
}

void WsClient::SendBinary(const std::string& data) {
  Impl& s = *impl_;
  if (s.closed) return;
  beast::error_code ec;
  s.ws.binary(true);
  s.ws.write(asio::buffer(data), ec);
  if (ec) s.closed = true;
}

void WsClient::Ping() {
  Impl& s = *impl_;
  if (s.closed) return;
  beast::error_code ec;
  s.ws.ping({}, ec);
  if (ec) s.closed = true;
}

std::optional<std::string> WsClient::Read(std::chrono::milliseconds timeout) {
  Impl& s = *impl_;
  if (s.closed) return std::nullopt;
  // One read stays outstanding across calls, so a time-out never cancels it (a cancelled
  // WebSocket read would leave the stream unusable).
  if (!s.reading) {
    s.reading = true;
    s.read_done = false;
    s.ws.async_read(s.buffer, [&s](beast::error_code e, size_t bytes) {
      s.read_ec = e;
      s.read_n = bytes;
      s.read_done = true;
    });
  }
  s.ioc.restart();
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!s.read_done && std::chrono::steady_clock::now() < deadline) {
    if (s.ioc.run_one_until(deadline) == 0 && s.ioc.stopped()) s.ioc.restart();
  }
  if (!s.read_done) return std::nullopt;
  s.reading = false;
  if (s.read_ec) {
    s.closed = true;
    return std::nullopt;
  }
  std::string out(static_cast<const char*>(s.buffer.data().data()), s.read_n);
  s.buffer.consume(s.buffer.size());
  return out;
}

bool WsClient::closed() const { return impl_->closed; }

uint16_t WsClient::close_code() const {
  return static_cast<uint16_t>(impl_->ws.reason().code);
}

void WsClient::Close(uint16_t code) {
  Impl& s = *impl_;
  if (s.closed || !s.connected) return;
  bool done = false;
  s.RunFor(std::chrono::seconds(2), done, [&] {
    s.ws.async_close(websocket::close_reason(static_cast<websocket::close_code>(code)), [&](beast::error_code) { done = true; });
  });
  if (!done) Abort();
  s.closed = true;
}

void WsClient::Abort() {
  Impl& s = *impl_;
  beast::error_code ec;
  beast::get_lowest_layer(s.ws).socket().close(ec);
  s.closed = true;
}

}  // namespace goat::server
