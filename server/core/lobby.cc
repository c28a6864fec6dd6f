#include "server/core/lobby.h"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <ctime>
#include <nlohmann/json.hpp>
#include <random>

#include "game/check.h"
#include "server/core/log.h"

namespace goat::server {
namespace ov = goat::overcooked;

std::optional<bool> TrainedDynamics(const std::string& agent) {
  // A remote agent ("dds:<name>") runs on its worker: its checkpoint may or may not be here too.
  const bool remote = agent.rfind("dds:", 0) == 0;
  std::string dir;
  try {
    dir = agents::CheckpointDir(remote ? agent.substr(4) : agent);
  } catch (const InputError&) {
    if (!remote) throw;
  }
  if (dir.empty()) return std::nullopt;
  std::ifstream in(std::filesystem::path(dir) / "config.json");
  const auto cfg = nlohmann::json::parse(in, nullptr, false);
  if (!cfg.is_object() || !cfg.contains("old_dynamics") || !cfg["old_dynamics"].is_boolean()) return std::nullopt;
  return cfg["old_dynamics"].get<bool>();
}

std::string CookingRule(bool old_dynamics) {
  return old_dynamics ? "A full pot starts cooking by itself as soon as it holds three ingredients."
                      : "Press SPACE at a full pot to start cooking it.";
}

AgentFactory EmbeddedAgentFactory() {
  return [](const std::string& name, uint64_t seed) { return MakeEmbeddedAgent(agents::MakeAgent(name), seed); };
}

Lobby::Lobby(ServerConfig config, HostFactory hosts, std::function<TimePoint()> clock,
             Metrics* metrics, AgentFactory agent_factory)
    : config_(std::move(config)),
      hosts_(std::move(hosts)),
      clock_(std::move(clock)),
      agent_factory_(std::move(agent_factory)),
      metrics_(metrics),
      admin_guard_(config_.admin_token),
      replays_(std::make_unique<ReplayStore>(
          config_.replays_dir, static_cast<uint64_t>(config_.replays_quota_mb) << 20)),
      id_rng_(std::random_device{}() ^ (static_cast<uint64_t>(std::random_device{}()) << 32)) {
  replays_->Recover();
}

Lobby::~Lobby() = default;

std::string Lobby::NewGameId() {
  std::string id;
  do {
    id = "g" + RandomHex128();
  } while (games_.count(id));
  return id;
}

std::shared_ptr<const ov::Layout> Lobby::LayoutFor(const std::string& name,
                                                   std::optional<bool> old_dynamics,
                                                   std::string* error) {
  // Only bundled layout names, never paths (spec §5.5).
  if (!ov::BundledLayoutText(name)) {
    std::string known;
    for (const auto& l : ov::BundledLayoutNames()) known += (known.empty() ? "" : ", ") + l;
    *error = "unknown layout '" + name + "' (known: " + known + ")";
    return nullptr;
  }
  if (!old_dynamics) {
    for (const auto& o : config_.layouts)
      if (o.name == name) old_dynamics = o.old_dynamics;
  }
  const int key = old_dynamics ? (*old_dynamics ? 1 : 0) : -1;
  auto it = layouts_.find({name, key});
  if (it != layouts_.end()) return it->second;
  ov::LayoutOptions opts;
  opts.old_dynamics = old_dynamics;
  try {
    auto layout = std::make_shared<const ov::Layout>(ov::Layout::Load(name, opts));
    layouts_[{name, key}] = layout;
    return layout;
  } catch (const InputError& e) {
    *error = e.what();
    return nullptr;
  }
}

Lobby::Created Lobby::Create(const ClientMessage& m, const std::shared_ptr<Viewer>& creator,
                             bool creator_is_bot, const std::string& player_id,
                             const std::string& address) {
  Created out;
  auto fail = [&](ErrorCode code, std::string message) {
    out.error = ProtocolError{code, std::move(message), m.id};
    return out;
  };
  int me = 0, open = 0;
  for (const auto& s : m.seats) {
    me += s.kind == SeatKindSpec::kMe;
    open += s.kind == SeatKindSpec::kOpen;
  }
  if (me > 1) return fail(ErrorCode::kBadMessage, "field 'seats': at most one seat of kind me");
  if (m.lockstep && !creator_is_bot)
    return fail(ErrorCode::kNotAllowed,
                "lockstep games are for bots only (hello as a bot with the server's bot token)");
  if (m.horizon && *m.horizon > config_.max_horizon)
    return fail(ErrorCode::kBadMessage, "field 'horizon': at most " +
                                            std::to_string(config_.max_horizon) + " on this server");
  if (m.tick_ms && (*m.tick_ms < config_.min_tick_ms || *m.tick_ms > config_.max_tick_ms))
    return fail(ErrorCode::kBadMessage, "field 'tick_ms': from " + std::to_string(config_.min_tick_ms) +
                                            " to " + std::to_string(config_.max_tick_ms) +
                                            " on this server");
  {
    const int64_t horizon = m.horizon.value_or(config_.horizon), tick = m.tick_ms.value_or(config_.tick_ms);
    if (!m.lockstep && horizon * tick > int64_t{config_.max_game_minutes} * 60000)
      return fail(ErrorCode::kBadMessage, "fields 'horizon' and 'tick_ms': a game of at most " +
                                              std::to_string(config_.max_game_minutes) + " minutes on this server");
  }
  // Free play records games a person plays in (the creator's seat or an open one); a browser's
  // agent-vs-agent game is only watched.
  const bool record = creator_is_bot ? config_.record_bot_games : config_.record_free_play && (me > 0 || open > 0);
  if (m.record && *m.record != record)
    return fail(ErrorCode::kNotAllowed,
                std::string("field 'record': this server decides what is recorded, and ") +
                    (creator_is_bot ? "bot games are " : "free-play games are ") +
                    (record ? "recorded" : "not recorded"));

  // Free play checks each agent against the server's offer before any is built.
  for (size_t i = 0; i < m.seats.size(); ++i) {
    if (m.seats[i].kind != SeatKindSpec::kAgent) continue;
    const std::string& name = m.seats[i].agent;
    const AgentOffer* offer = nullptr;
    for (const auto& a : config_.agents)
      if (a.name == name) offer = &a;
    bool layout_ok = offer && (offer->layouts.empty() ||
                               std::find(offer->layouts.begin(), offer->layouts.end(), m.layout) !=
                                   offer->layouts.end());
    if (!layout_ok) {
      std::string known;
      for (const auto& a : config_.agents)
        if (a.layouts.empty() ||
            std::find(a.layouts.begin(), a.layouts.end(), m.layout) != a.layouts.end())
          known += (known.empty() ? "" : ", ") + a.name;
      return fail(ErrorCode::kBadAgent, "field 'seats[" + std::to_string(i) + "].agent': agent '" +
                                            name + "' is not offered on " + m.layout +
                                            " (offered: " + known + ")");
    }
  }
  GameSpec spec;
  spec.layout = m.layout;
  spec.old_dynamics = m.old_dynamics;
  spec.horizon = m.horizon.value_or(config_.horizon);
  spec.tick_ms = m.tick_ms.value_or(config_.tick_ms);
  spec.lockstep = m.lockstep;
  spec.seed = m.seed;
  spec.record_replay = record;
  spec.address = address;
  if (me == 0) spec.spectator = creator;  // agent vs agent (or open seats): watch
  for (const auto& seat : m.seats) {
    SeatPlan p;
    switch (seat.kind) {
      case SeatKindSpec::kMe:
        p.kind = creator_is_bot ? SeatKind::kBot : SeatKind::kHuman;
        p.viewer = creator;
        p.detail = m.detail;
        p.player_id = player_id;
        break;
      case SeatKindSpec::kAgent:
        p.kind = SeatKind::kAgent;
        p.agent = seat.agent;
        break;
      case SeatKindSpec::kOpen:
        p.kind = SeatKind::kOpen;
        break;
    }
    spec.seats.push_back(std::move(p));
  }
  return CreateGame(std::move(spec), m.id);
}

bool Lobby::Full(const std::string& address, std::optional<ProtocolError>* error, std::optional<int64_t> ref) {
  const auto it = games_per_address_.find(address);  // find: a refused address adds no entry
  const bool server_full = static_cast<int>(games_.size()) >= config_.max_games;
  if (!server_full && (it == games_per_address_.end() || it->second < config_.max_games_per_ip)) return false;
  if (metrics_) metrics_->refused_games.fetch_add(1, std::memory_order_relaxed);
  log::Limited(log::Level::kWarn, "refused", address,
               {{"what", "game"}, {"why", server_full ? "max_games" : "max_games_per_ip"}, {"address", address}});
  *error = ProtocolError{ErrorCode::kCapacity,
                         server_full ? "the server is full (" + std::to_string(config_.max_games) +
                                           " games); try again shortly"
                                     : "this address already has " + std::to_string(config_.max_games_per_ip) +
                                           " games running; finish one first",
                         ref};
  return true;
}

Lobby::Created Lobby::CreateGame(GameSpec spec, std::optional<int64_t> ref) {
  Created out;
  auto fail = [&](ErrorCode code, std::string message) {
    out.error = ProtocolError{code, std::move(message), ref};
    return out;
  };
  // The game caps, checked under mu_: first before any agent is built (a refused game must not
  // cost a checkpoint load), again when the game is added (another may have come between).
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (Full(spec.address, &out.error, ref)) return out;
  }
  // A checkpoint is played under the dynamics it was trained with: they decide the game's unless
  // the plan names other ones (then the game is refused).
  for (size_t i = 0; i < spec.seats.size(); ++i) {
    if (spec.seats[i].kind != SeatKind::kAgent) continue;
    const auto trained = TrainedDynamics(spec.seats[i].agent);
    if (!trained) continue;
    if (spec.old_dynamics && *spec.old_dynamics != *trained)
      return fail(ErrorCode::kBadAgent, "agent '" + spec.seats[i].agent + "' was trained with " +
                                            (*trained ? "old" : "new") + " dynamics; this game asks for " +
                                            (*spec.old_dynamics ? "old" : "new") + " ones");
    spec.old_dynamics = trained;
  }
  Rng seeds(0);
  uint64_t seed = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    seed = spec.seed.value_or(id_rng_.Next() >> 11);
  }
  seeds = Rng(seed);
  std::vector<std::unique_ptr<SeatAgent>> made(spec.seats.size());
  for (size_t i = 0; i < spec.seats.size(); ++i) {
    if (spec.seats[i].kind != SeatKind::kAgent) continue;
    try {
      made[i] = agent_factory_(spec.seats[i].agent, seeds.Fork(i + 1).Next());
    } catch (const InputError& e) {
      return fail(ErrorCode::kBadAgent, e.what());
    }
  }

  std::lock_guard<std::mutex> lock(mu_);
  std::string layout_error;
  auto layout = LayoutFor(spec.layout, spec.old_dynamics, &layout_error);
  if (!layout) return fail(ErrorCode::kBadLayout, layout_error);
  if (layout->num_players() != static_cast<int>(spec.seats.size()))
    return fail(ErrorCode::kBadLayout, "layout '" + spec.layout + "' is not a " +
                                           std::to_string(spec.seats.size()) + "-player layout");
  if (Full(spec.address, &out.error, ref)) return out;

  GameConfig gc;
  gc.id = NewGameId();
  gc.layout = layout;
  gc.horizon = spec.horizon;
  gc.tick_ms = spec.tick_ms;
  gc.countdown_ms = spec.countdown_ms.value_or(config_.countdown_ms);
  gc.agent_grace_ms = config_.agent_grace_ms;
  gc.lockstep_timeout_ms = config_.lockstep_timeout_ms;
  gc.lockstep = spec.lockstep;
  gc.seed = seed;
  gc.metrics = metrics_;
  gc.trial_id = spec.trial_id;
  gc.pause_grace_ms = spec.pause_grace_ms;
  gc.masked = spec.masked;
  {
    // Every game of an address shares its step budget: lockstep steps wait for tokens, real-time
    // steps (never delayed) are charged to it.
    auto& weak = budgets_[spec.address];
    gc.step_budget = weak.lock();
    if (!gc.step_budget) {
      const double rate = config_.max_steps_per_s_per_ip;
      gc.step_budget = std::make_shared<StepBudget>(rate, std::max(1.0, rate / 10));
      weak = gc.step_budget;
    }
  }
  const bool any_open = std::any_of(spec.seats.begin(), spec.seats.end(),
                                    [](const SeatPlan& p) { return p.kind == SeatKind::kOpen; });
  if (any_open)
    gc.join_deadline = clock_() + std::chrono::seconds(spec.open_seat_timeout_s.value_or(config_.open_seat_timeout_s));
  if (spec.recorder) {
    gc.recorder = std::move(spec.recorder);
  } else if (spec.record_replay) {
    std::time_t wall = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&wall, &tm);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", &tm);
    gc.recorder = replays_->Open(std::string(stamp) + "_" + layout->name() + "_" + gc.id + ".jsonl");
  }
  std::vector<SeatInit> seats(spec.seats.size());
  for (size_t i = 0; i < spec.seats.size(); ++i) {
    SeatPlan& p = spec.seats[i];
    seats[i].kind = p.kind;
    seats[i].viewer = p.viewer;
    seats[i].detail = p.detail;
    seats[i].player_id = p.player_id;
    seats[i].join_key = p.join_key;
    if (p.kind == SeatKind::kAgent) {
      seats[i].agent = std::move(made[i]);
      if (seats[i].player_id.empty()) seats[i].player_id = "ai:" + p.agent;
    }
  }
  auto live = std::make_shared<LiveGame>();
  live->id = gc.id;
  live->layout = spec.layout;
  live->address = spec.address;
  live->game = std::make_shared<Game>(std::move(gc), std::move(seats));
  ++games_per_address_[spec.address];
  if (spec.spectator) live->game->AddSpectator(spec.spectator);
  // Free play lists games with seats anyone may join; keyed seats are not listed.
  live->open_for_join = std::any_of(spec.seats.begin(), spec.seats.end(), [](const SeatPlan& p) {
    return p.kind == SeatKind::kOpen && p.join_key.empty();
  });
  std::weak_ptr<LiveGame> weak = live;
  live->host = hosts_([this, weak] {
    auto l = weak.lock();
    if (!l || l->over) return;
    l->game->OnWake(clock_());
    l->host->Arm(l->game->NextWake());
  });
  live->game->on_delivered = [weak] {
    if (auto l = weak.lock()) l->delivered = true;
  };
  live->game->on_over = [this, weak](Game&) {
    if (auto l = weak.lock()) OnOver(l);
  };
  games_[live->id] = live;
  // The game's first wake (its join deadline while a seat is open), on its own context: a game
  // nobody joins ends by itself ("expired") and frees its place.
  live->host->Post([weak] {
    if (auto l = weak.lock(); l && !l->over) l->host->Arm(l->game->NextWake());
  });
  out.live = live;
  return out;
}

void Lobby::OnOver(const std::shared_ptr<LiveGame>& live) {
  live->over = true;
  live->host->Arm(std::nullopt);
  if (live->game->over_reason() == "expired" && metrics_)
    metrics_->games_expired.fetch_add(1, std::memory_order_relaxed);
  std::lock_guard<std::mutex> lock(mu_);
  if (games_.erase(live->id) > 0) {
    auto it = games_per_address_.find(live->address);
    if (it != games_per_address_.end() && --it->second <= 0) games_per_address_.erase(it);
    for (auto b = budgets_.begin(); b != budgets_.end();)
      b = b->second.expired() ? budgets_.erase(b) : std::next(b);
  }
}

std::shared_ptr<LiveGame> Lobby::Find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = games_.find(id);
  return it == games_.end() ? nullptr : it->second;
}

void Lobby::Run(const std::shared_ptr<LiveGame>& live, std::function<void(Game&)> fn) {
  live->host->Post([this, live, fn = std::move(fn)] {
    if (!live->over) fn(*live->game);
    {
      std::lock_guard<std::mutex> lock(mu_);
      live->open_for_join = !live->over && live->game->open_to_anyone();
    }
    if (!live->over) live->host->Arm(live->game->NextWake());
  });
}

void Lobby::EndAll(const std::string& reason) {
  std::vector<std::shared_ptr<LiveGame>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto& [id, live] : games_) all.push_back(live);
  }
  for (auto& live : all) Run(live, [this, reason](Game& g) { g.End(reason); });
}

size_t Lobby::num_games() const {
  std::lock_guard<std::mutex> lock(mu_);
  return games_.size();
}

std::vector<std::pair<std::string, std::string>> Lobby::OpenGames() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& [id, live] : games_)
    if (live->open_for_join) out.emplace_back(id, live->layout);
  return out;
}

std::string Lobby::LobbyJson() const {
  nlohmann::json j;
  j["free_play"] = config_.free_play;
  j["layouts"] = nlohmann::json::array();
  for (const auto& l : config_.layouts) {
    bool old = l.old_dynamics.value_or(false);
    if (!l.old_dynamics) {
      try {
        old = ov::Layout::Load(l.name).old_dynamics();
      } catch (const InputError&) {
      }
    }
    j["layouts"].push_back({{"name", l.name}, {"title", LayoutTitle(l.name)}, {"old_dynamics", old}, {"rule", CookingRule(old)}});
  }
  j["agents"] = nlohmann::json::array();
  if (!config_.free_play) return j.dump();  // a study deployment: nothing about agents or games
  for (const auto& a : config_.agents) {
    nlohmann::json e = {{"name", a.name}, {"label", a.label}, {"layouts", a.layouts}};
    if (const auto trained = TrainedDynamics(a.name)) e["old_dynamics"] = *trained;  // the game uses these
    j["agents"].push_back(std::move(e));
  }
  j["open_games"] = nlohmann::json::array();
  for (const auto& [id, layout] : OpenGames()) j["open_games"].push_back({{"game_id", id}, {"layout", layout}});
  j["tick_ms"] = config_.tick_ms;
  j["horizon"] = config_.horizon;
  return j.dump();
}

}  // namespace goat::server
