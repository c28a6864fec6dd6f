// The listener: accepts connections under the global and per-address caps (with a back-off when out
// of descriptors), and the admin token check with its per-address lockout.
#include "server/net/http_session.h"
#include "server/net/http_util.h"

namespace goat::server {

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
      StartHttpSession(*this, std::move(socket), std::make_unique<ConnSlot>(*this, ip, proxied));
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
  const std::string given = StartsWith(authorization, "Bearer ") ? std::string(authorization.substr(7)) : "";
  switch (lobby->admin_guard().Check(given, ip, BudgetClock::now())) {
    case AdminGuard::Result::kOk:
      return Auth::kOk;
    case AdminGuard::Result::kNoToken:
      return Auth::kNoToken;
    case AdminGuard::Result::kLocked:
      return Auth::kLocked;
    case AdminGuard::Result::kDenied:
      break;
  }
  metrics.refused_auth.fetch_add(1, std::memory_order_relaxed);
  log::Limited(log::Level::kWarn, "refused", ip, {{"what", "admin"}, {"why", "bad token"}, {"address", ip}});
  return Auth::kDenied;
}

}  // namespace goat::server
