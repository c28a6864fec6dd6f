#include "server/net/load.h"

#include <utility>  // Boost 1.74 asio/awaitable.hpp needs std::exchange

#include <boost/asio.hpp>
#include <boost/beast.hpp>
#include <chrono>
#include <deque>
#include <memory>

#include "game/rng.h"

namespace goat::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

namespace {

class LoadClient : public std::enable_shared_from_this<LoadClient> {
 public:
  LoadClient(asio::io_context& ioc, const LoadOptions& o, LoadReport& report, uint64_t seed)
      : ws_(ioc), o_(o), report_(report), rng_(seed) {}

  void Start(const tcp::endpoint& ep, const std::string& source) {
    if (!source.empty()) {
      beast::error_code ec;
      auto& sock = beast::get_lowest_layer(ws_).socket();
      sock.open(tcp::v4(), ec);
      if (!ec) sock.bind(tcp::endpoint(asio::ip::make_address(source), 0), ec);
      if (ec) {
        if (report_.connect_failures++ == 0) report_.first_connect_error = "bind " + source + ": " + ec.message();
        return;
      }
    }
    beast::get_lowest_layer(ws_).expires_after(std::chrono::seconds(30));
    beast::get_lowest_layer(ws_).async_connect(ep, [self = shared_from_this()](beast::error_code ec) {
      if (ec) {
        if (self->report_.connect_failures++ == 0) self->report_.first_connect_error = "connect: " + ec.message();
        return;
      }
      beast::get_lowest_layer(self->ws_).expires_never();
      self->ws_.async_handshake(self->o_.host, "/ws", [self](beast::error_code ec2) {
        if (ec2) {
          if (self->report_.connect_failures++ == 0) self->report_.first_connect_error = "handshake: " + ec2.message();
          return;
        }
        ++self->report_.connected;
        std::string hello = R"({"type":"hello","protocol":1,"client":"bot")";
        if (!self->o_.token.empty()) hello += ",\"token\":\"" + self->o_.token + "\"";
        self->Send(hello + "}");
        self->Read();
      });
    });
  }

 private:
  void Read() {
    ws_.async_read(buf_, [self = shared_from_this()](beast::error_code ec, size_t n) {
      if (ec) return;  // closed (the server ended the game and shut down, or dropped us)
      std::string_view m(static_cast<const char*>(self->buf_.data().data()), n);
      self->OnMessage(m);
      self->buf_.consume(self->buf_.size());
      self->Read();
    });
  }

  static int64_t IntAfter(std::string_view m, std::string_view key) {
    size_t at = m.find(key);
    if (at == std::string_view::npos) return -1;
    int64_t v = 0;
    for (size_t i = at + key.size(); i < m.size() && m[i] >= '0' && m[i] <= '9'; ++i) v = v * 10 + (m[i] - '0');
    return v;
  }

  void Act(int64_t t) {
    const int a = static_cast<int>(rng_.Below(6));
    Send("{\"type\":\"action\",\"action\":" + std::to_string(a) + ",\"t\":" + std::to_string(t) + "}");
    ++report_.actions;
  }

  static std::string_view TypeOf(std::string_view m) {
    size_t at = m.find(R"("type":")");
    if (at == std::string_view::npos) return {};
    at += 8;
    size_t end = m.find('"', at);
    return end == std::string_view::npos ? std::string_view{} : m.substr(at, end - at);
  }

  void OnMessage(std::string_view m) {
    // Game messages carry "type" first; the others are matched by their type field.
    const std::string_view type = m.rfind(R"({"type":"state")", 0) == 0 ? "state" : TypeOf(m);
    if (type == "state") {
      ++report_.states;
      if (IntAfter(m, "\"steps_left\":") > 0) Act(IntAfter(m, "\"timestep\":"));
    } else if (type == "welcome") {
      Send("{\"type\":\"create\",\"layout\":\"" + o_.layout +
           "\",\"seats\":[{\"kind\":\"me\"},{\"kind\":\"agent\",\"agent\":\"" + o_.partner +
           "\"}],\"horizon\":" + std::to_string(o_.horizon) +
           ",\"tick_ms\":" + std::to_string(o_.tick_ms) + "}");
    } else if (type == "game_start") {
      ++report_.games_started;
      Act(IntAfter(m, "\"timestep\":"));
    } else if (type == "game_over") {
      ++report_.games_over;
      over_ = true;
    } else if (type == "error") {
      if (over_) {
        ++report_.errors_after_game_over;  // an action that crossed game_over in flight
      } else if (report_.errors++ == 0) {
        report_.first_error = std::string(m.substr(0, 300));
      }
    }
  }

  void Send(std::string text) {
    out_.push_back(std::move(text));
    if (!writing_) Write();
  }
  void Write() {
    if (out_.empty()) {
      writing_ = false;
      return;
    }
    writing_ = true;
    ws_.text(true);
    ws_.async_write(asio::buffer(out_.front()), [self = shared_from_this()](beast::error_code ec, size_t) {
      self->out_.pop_front();
      if (ec) {
        self->out_.clear();
        self->writing_ = false;
        return;
      }
      self->Write();
    });
  }

  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buf_;
  const LoadOptions& o_;
  LoadReport& report_;
  Rng rng_;
  std::deque<std::string> out_;
  bool writing_ = false;
  bool over_ = false;
};

}  // namespace

LoadReport RunLoad(const LoadOptions& o) {
  LoadReport report;
  asio::io_context ioc(1);
  tcp::endpoint ep(asio::ip::make_address(o.host), static_cast<unsigned short>(o.port));
  const auto start = std::chrono::steady_clock::now();
  // Ramp: start clients at connects_per_s from a timer.
  asio::steady_timer ramp(ioc);
  int launched = 0;
  Rng seeds(o.seed);
  std::function<void()> launch = [&] {
    const int batch = std::max(1, o.connects_per_s / 20);
    for (int i = 0; i < batch && launched < o.clients; ++i, ++launched) {
      std::string source;
      if (o.clients_per_address > 0) {
        const int k = launched / o.clients_per_address;
        source = "127.0.1." + std::to_string(1 + k % 250);
        if (k >= 250) source = "127.0." + std::to_string(2 + k / 250) + "." + std::to_string(1 + k % 250);
      }
      std::make_shared<LoadClient>(ioc, o, report, seeds.Next())->Start(ep, source);
    }
    if (launched < o.clients) {
      ramp.expires_after(std::chrono::milliseconds(50));
      ramp.async_wait([&](beast::error_code ec) {
        if (!ec) launch();
      });
    }
  };
  launch();
  ioc.run_for(std::chrono::milliseconds(static_cast<int64_t>(o.max_seconds * 1000)));
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace goat::server
