#include "server/net/server.h"

#include <boost/asio/signal_set.hpp>

#include "server/net/http_util.h"
#include "server/net/server_impl.h"

namespace goat::server {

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
  std::vector<std::shared_ptr<Connection>> open;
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
