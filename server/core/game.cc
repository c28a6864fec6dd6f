#include "server/core/game.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>

#include "game/action_json.h"
#include "game/state_json.h"
#include "server/core/log.h"
#include "server/core/protocol.h"

namespace goat::server {
namespace ov = goat::overcooked;

namespace {

constexpr int kStay = 4;

class EmbeddedAgent final : public SeatAgent {
 public:
  EmbeddedAgent(std::unique_ptr<agents::Agent> agent, uint64_t seed)
      : agent_(std::move(agent)), rng_(seed) {}
  std::string name() const override { return agent_->name(); }
  void Reset(const ov::Layout& layout, int seat) override {
    agent_->Reset(layout, seat);
    ready_.reset();
  }
  void Begin(const ov::State& state) override { ready_ = agent_->Act(state, rng_); }
  std::optional<int> Ready() const override { return ready_; }

 private:
  std::unique_ptr<agents::Agent> agent_;
  Rng rng_;
  std::optional<int> ready_;
};

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

// ,"<codes_key>":[a0,a1],"sparse_r_by_agent":[..],"shaped_r_by_agent":[..],"events":{..}
void AppendStepDetail(std::string& out, const char* codes_key, const uint8_t* joint,
                      const ov::StepResult& r, int n) {
  out += ",\"";
  out += codes_key;
  out += "\":[";
  for (int i = 0; i < n; ++i) out += (i ? "," : "") + std::to_string(joint[i]);
  out += "],\"sparse_r_by_agent\":[";
  for (int i = 0; i < n; ++i) {
    if (i) out += ',';
    AppendNumber(out, r.sparse[i]);
  }
  out += "],\"shaped_r_by_agent\":[";
  for (int i = 0; i < n; ++i) {
    if (i) out += ',';
    AppendNumber(out, r.shaped[i]);
  }
  out += "],\"events\":";
  ov::AppendEventsJson(out, r, n);
}


}  // namespace

std::unique_ptr<SeatAgent> MakeEmbeddedAgent(std::unique_ptr<agents::Agent> agent, uint64_t seed) {
  return std::make_unique<EmbeddedAgent>(std::move(agent), seed);
}

void AppendNumber(std::string& out, double x) {
  if (!std::isfinite(x)) {
    out += "null";
  } else if (x == std::floor(x) && std::fabs(x) < 1e15) {
    out += std::to_string(static_cast<int64_t>(x));
  } else {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", x);
    out += buf;
  }
}

std::string LayoutTitle(const std::string& name) {
  if (name == "counter_circuit_o_1order" || name == "counter_circuit") return "Counter Circuit";
  if (name == "diverse_counter_circuit_6x5") return "Multi-Strategy Counter";
  return TitleCase(name);
}

std::string TitleCase(const std::string& name) {
  std::string t;
  bool up = true;
  for (char c : name) {
    if (c == '_') {
      t += ' ';
      up = true;
    } else {
      t += up ? static_cast<char>(std::toupper(static_cast<unsigned char>(c))) : c;
      up = false;
    }
  }
  return t;
}

static std::string TerrainJson(const ov::Layout& layout) {
  std::string out = "[";
  for (size_t y = 0; y < layout.grid_rows().size(); ++y) {
    if (y) out += ',';
    out += '[';
    const std::string& row = layout.grid_rows()[y];
    for (size_t x = 0; x < row.size(); ++x) {
      if (x) out += ',';
      out += '"';
      out += row[x];
      out += '"';
    }
    out += ']';
  }
  return out + "]";
}

std::string LayoutJson(const ov::Layout& layout) {
  std::string out = "{\"name\":" + JsonString(layout.name()) +
                    ",\"title\":" + JsonString(LayoutTitle(layout.name())) +
                    ",\"width\":" + std::to_string(layout.width()) +
                    ",\"height\":" + std::to_string(layout.height()) +
                    ",\"terrain\":" + TerrainJson(layout) +
                    ",\"old_dynamics\":" + (layout.old_dynamics() ? "true" : "false") + "}";
  return out;
}

Game::Game(GameConfig config, std::vector<SeatInit> seats) : config_(std::move(config)) {
  const ov::Layout& L = *config_.layout;
  if (static_cast<int>(seats.size()) != L.num_players())
    throw std::invalid_argument("a game needs one seat per player of its layout");
  if (config_.trial_id.empty()) config_.trial_id = config_.id;
  state_ = L.start_state();
  layout_json_ = LayoutJson(L);
  terrain_json_ = TerrainJson(L);
  seats_.resize(seats.size());
  for (size_t i = 0; i < seats.size(); ++i) {
    Seat& s = seats_[i];
    s.kind = seats[i].kind;
    s.player_id = seats[i].player_id;
    if (s.kind == SeatKind::kAgent) {
      if (!seats[i].agent) throw std::invalid_argument("an agent seat needs an agent");
      s.agent = std::move(seats[i].agent);
      s.agent_name = s.agent->name();
      s.agent->Reset(L, static_cast<int>(i));
      if (s.player_id.empty()) s.player_id = "ai:" + s.agent_name;
    } else if (s.kind == SeatKind::kHuman || s.kind == SeatKind::kBot) {
      if (!seats[i].viewer) throw std::invalid_argument("a connection seat needs a viewer");
      ViewerEntry* v = FindViewer(seats[i].viewer.get());
      if (!v) {
        viewers_.push_back({seats[i].viewer, {}, seats[i].detail});
        v = &viewers_.back();
      }
      v->seats.push_back(static_cast<int>(i));
    }
  }
}

Game::~Game() = default;

bool Game::waiting_for_players() const {
  return std::any_of(seats_.begin(), seats_.end(),
                     [](const Seat& s) { return s.kind == SeatKind::kOpen; });
}

Game::ViewerEntry* Game::FindViewer(const Viewer* v) {
  for (auto& e : viewers_)
    if (e.viewer.get() == v) return &e;
  return nullptr;
}
const Game::ViewerEntry* Game::FindViewer(const Viewer* v) const {
  for (const auto& e : viewers_)
    if (e.viewer.get() == v) return &e;
  return nullptr;
}
bool Game::HasViewer(const Viewer* v) const { return FindViewer(v) != nullptr; }

int Game::Join(std::shared_ptr<Viewer> viewer, std::optional<int> seat, bool detail, SeatKind kind,
               const std::string& player_id) {
  if (phase_ != Phase::kWaiting) return -1;
  int chosen = -1;
  if (seat) {
    if (*seat >= 0 && *seat < static_cast<int>(seats_.size()) &&
        seats_[*seat].kind == SeatKind::kOpen)
      chosen = *seat;
  } else {
    for (size_t i = 0; i < seats_.size() && chosen < 0; ++i)
      if (seats_[i].kind == SeatKind::kOpen) chosen = static_cast<int>(i);
  }
  if (chosen < 0) return -1;
  seats_[chosen].kind = kind;
  seats_[chosen].player_id = player_id;
  ViewerEntry* v = FindViewer(viewer.get());
  if (!v) {
    viewers_.push_back({std::move(viewer), {}, detail});
    v = &viewers_.back();
  }
  v->seats.push_back(chosen);
  return chosen;
}

void Game::AddSpectator(std::shared_ptr<Viewer> viewer) {
  if (FindViewer(viewer.get())) return;
  viewers_.push_back({std::move(viewer), {}, false});
  if (phase_ == Phase::kRunning) SendGameStart(viewers_.back());
}

std::string Game::GameStartJson(const std::vector<int>& you) const {
  const int steps_left = config_.horizon - state_.timestep;
  std::string out = "{\"type\":\"game_start\",\"game_id\":" + JsonString(config_.id) +
                    ",\"resumed\":false,\"layout\":" + layout_json_ + ",\"you\":[";
  for (size_t i = 0; i < you.size(); ++i) out += (i ? "," : "") + std::to_string(you[i]);
  out += "],\"colors\":[";
  static const char* kColors[] = {"blue", "green", "orange", "purple", "red"};
  for (size_t i = 0; i < seats_.size(); ++i) {
    out += i ? ",\"" : "\"";
    out += kColors[i % 5];
    out += '"';
  }
  out += "],\"seats\":[";
  for (size_t i = 0; i < seats_.size(); ++i) {
    static const char* kKinds[] = {"open", "human", "bot", "agent"};
    out += i ? ",{" : "{";
    out += "\"kind\":\"" + std::string(kKinds[static_cast<int>(seats_[i].kind)]) + "\"";
    if (seats_[i].kind == SeatKind::kAgent) out += ",\"agent\":" + JsonString(seats_[i].agent_name);
    out += '}';
  }
  out += "],\"horizon\":" + std::to_string(config_.horizon) +
         ",\"tick_ms\":" + std::to_string(config_.tick_ms) + ",\"sync\":\"" +
         (config_.lockstep ? "lockstep" : "realtime") + "\",\"countdown_ms\":" +
         std::to_string(config_.lockstep ? 0 : config_.countdown_ms) +
         ",\"seed\":" + std::to_string(config_.seed) + ",\"state\":";
  ov::AppendStateJson(out, *config_.layout, state_, ov::StateFormat::kPackage);
  out += ",\"timestep\":" + std::to_string(state_.timestep) + ",\"score\":";
  AppendNumber(out, score_);
  out += ",\"steps_left\":" + std::to_string(steps_left) + ",\"time_left\":";
  AppendNumber(out, steps_left * config_.tick_ms / 1000.0);
  out += '}';
  return out;
}

void Game::SendGameStart(ViewerEntry& v) {
  v.viewer->Send(std::make_shared<const std::string>(GameStartJson(v.seats)), true);
}

void Game::Start(TimePoint now) {
  if (phase_ != Phase::kWaiting || waiting_for_players()) return;
  phase_ = Phase::kRunning;
  t0_ = config_.lockstep ? now : now + std::chrono::milliseconds(config_.countdown_ms);
  next_tick_ = config_.lockstep ? now + std::chrono::milliseconds(config_.lockstep_timeout_ms)
                                : t0_ + std::chrono::milliseconds(config_.tick_ms);
  if (config_.metrics) {
    config_.metrics->games_started.fetch_add(1, std::memory_order_relaxed);
    config_.metrics->games_live.fetch_add(1, std::memory_order_relaxed);
  }
  const std::string kinds = SeatKindsText();
  log::Info("game_start", {{"game", config_.id}, {"layout", config_.layout->name()}, {"seats", kinds},
                           {"sync", config_.lockstep ? "lockstep" : "realtime"},
                           {"horizon", config_.horizon}, {"tick_ms", config_.tick_ms},
                           {"recorded", config_.recorder != nullptr}});
  for (auto& v : viewers_) SendGameStart(v);
  BeginAgents();
}

void Game::BeginAgents() {
  for (auto& s : seats_)
    if (s.kind == SeatKind::kAgent) s.agent->Begin(state_);
}

ActionOutcome Game::OnAction(const Viewer* viewer, int action, bool repeat,
                             std::optional<int64_t> t, TimePoint now) {
  const ViewerEntry* v = FindViewer(viewer);
  if (!v || v->seats.empty()) return ActionOutcome::kNotYourSeat;
  if (phase_ != Phase::kRunning) return ActionOutcome::kNotPlaying;
  // A connection holding several seats steers the first (bots normally hold one).
  Seat& seat = seats_[v->seats.front()];
  if (config_.lockstep) {
    if (t && *t != state_.timestep) {
      ++dropped_inputs_;
      return ActionOutcome::kStale;
    }
    if (seat.lockstep_action) return ActionOutcome::kDuplicate;
    seat.lockstep_action = action;
    if (LockstepComplete()) {
      lockstep_timeouts_ = 0;
      LockstepStep(now);
    }
    return ActionOutcome::kQueued;
  }
  auto drop = [&] {
    ++dropped_inputs_;
    if (config_.metrics) config_.metrics->dropped_inputs.fetch_add(1, std::memory_order_relaxed);
    return ActionOutcome::kDropped;
  };
  if (now < t0_) return drop();  // countdown: dropped, not queued
  if (t && *t < state_.timestep) {
    ++dropped_inputs_;
    return ActionOutcome::kStale;
  }
  auto cap = static_cast<size_t>(config_.queue_capacity);
  if (repeat ? !seat.queue.empty() : seat.queue.size() >= cap) return drop();
  seat.queue.push_back(action);
  return ActionOutcome::kQueued;
}

std::string Game::SeatKindsText() const {
  static const char* kKinds[] = {"open", "human", "bot", "agent"};
  std::string kinds;
  for (const auto& s : seats_) kinds += (kinds.empty() ? "" : ",") + std::string(kKinds[static_cast<int>(s.kind)]);
  return kinds;
}

void Game::LockstepStep(TimePoint now) {
  if (config_.step_budget) {
    if (auto wait = config_.step_budget->Take(now)) {
      if (!budget_wait_ && config_.metrics)
        config_.metrics->budget_waits.fetch_add(1, std::memory_order_relaxed);
      budget_wait_ = *wait;
      return;
    }
  }
  budget_wait_.reset();
  DoStep(now, 0);
}

bool Game::LockstepComplete() const {
  for (const auto& s : seats_)
    if ((s.kind == SeatKind::kBot || s.kind == SeatKind::kHuman) && !s.lockstep_action) return false;
  return true;
}

std::optional<TimePoint> Game::NextWake() const {
  if (phase_ == Phase::kWaiting) return config_.join_deadline;
  if (phase_ != Phase::kRunning) return std::nullopt;
  if (grace_until_) return grace_until_;
  if (config_.lockstep && LockstepComplete()) return budget_wait_ ? *budget_wait_ : t0_;  // at once
  return next_tick_;
}

void Game::OnWake(TimePoint now) {
  if (phase_ == Phase::kWaiting && config_.join_deadline && now >= *config_.join_deadline) {
    Finish("expired", nullptr);
    return;
  }
  if (phase_ != Phase::kRunning) return;
  if (config_.lockstep) {
    if (LockstepComplete()) {
      if (budget_wait_ && now < *budget_wait_) return;
      LockstepStep(now);
      return;
    }
    if (now < next_tick_) return;
    if (++lockstep_timeouts_ >= 3) {
      End("bot_timeout");
      return;
    }
    DoStep(now, 0);  // missing bot actions are STAY
    return;
  }
  if (now < next_tick_) return;
  if (!grace_until_) {
    pending_late_ms_ = Ms(now - next_tick_);
    bool all_ready = true;
    for (auto& s : seats_)
      if (s.kind == SeatKind::kAgent && !s.agent->Ready().has_value()) all_ready = false;
    if (!all_ready && config_.agent_grace_ms > 0) {
      grace_until_ = now + std::chrono::milliseconds(config_.agent_grace_ms);
      return;
    }
  }
  DoStep(now, pending_late_ms_);
}

void Game::DoStep(TimePoint now, double late_ms) {
  const ov::Layout& L = *config_.layout;
  const int n = static_cast<int>(seats_.size());
  uint8_t joint[ov::kMaxPlayers] = {};
  bool missed[ov::kMaxPlayers] = {};
  for (int i = 0; i < n; ++i) {
    Seat& s = seats_[i];
    int a = kStay;
    if (s.kind == SeatKind::kAgent) {
      auto got = s.agent->Ready();
      if (got) {
        a = *got;
      } else {
        missed[i] = true;
      }
    } else if (config_.lockstep) {
      if (s.lockstep_action) a = *s.lockstep_action;
      s.lockstep_action.reset();
    } else if (!s.queue.empty()) {
      a = s.queue.front();
      s.queue.pop_front();
    }
    joint[i] = static_cast<uint8_t>(a);
  }
  grace_until_.reset();

  const ov::State before = state_;
  ov::StepResult r;
  ov::StepInPlace(L, state_, joint, r);
  double reward = 0;
  for (int i = 0; i < n; ++i) reward += r.sparse[i];
  score_ += reward;

  bool any_miss = false;
  for (int i = 0; i < n; ++i) {
    if (missed[i]) {
      any_miss = true;
      if (deadline_misses_++ == 0)
        log::Warn("agent_deadline_miss", {{"game", config_.id}, {"seat", i}, {"agent", seats_[i].agent_name},
                                          {"t", state_.timestep}, {"note", "first of this game; STAY played"}});
      if (config_.metrics)
        config_.metrics->agent_deadline_misses.fetch_add(1, std::memory_order_relaxed);
    }
  }
  if (!config_.lockstep) {
    if (config_.step_budget) config_.step_budget->Charge(now);
    if (late_ms > config_.tick_ms / 3.0) {
      ++late_ticks_;
      if (now - last_late_log_ >= std::chrono::seconds(10)) {  // at most one warning per 10 s
        last_late_log_ = now;
        log::Warn("tick_late", {{"game", config_.id}, {"late_ms", std::round(late_ms * 10) / 10},
                                {"late_ticks_so_far", late_ticks_}});
      }
    }
    lateness_ms_.push_back(static_cast<float>(late_ms));
    if (config_.metrics) config_.metrics->tick_lateness.Add(late_ms);
    const auto tick = std::chrono::milliseconds(config_.tick_ms);
    if (late_ms > config_.tick_ms) {
      next_tick_ = now + tick;  // move the timeline; never run extra steps to catch up
    } else {
      next_tick_ += tick;
    }
  } else {
    next_tick_ = now + std::chrono::milliseconds(config_.lockstep_timeout_ms);
  }
  if (config_.metrics) config_.metrics->ticks.fetch_add(1, std::memory_order_relaxed);

  const int t = before.timestep;
  const int steps_left = config_.horizon - state_.timestep;
  const double time_left = steps_left * config_.tick_ms / 1000.0;

  if (config_.recorder) {
    std::string line = "{\"state\":";
    ov::AppendStateJson(line, L, before, ov::StateFormat::kPackage);
    line += ",\"joint_action\":";
    ov::AppendJointActionJson(line, joint, n);
    line += ",\"reward\":";
    AppendNumber(line, reward);
    line += ",\"score\":";
    AppendNumber(line, score_);
    line += ",\"time_left\":";
    AppendNumber(line, time_left);
    line += ",\"time_elapsed\":";
    AppendNumber(line, config_.lockstep ? 0.0 : std::max(0.0, Ms(now - t0_)) / 1000.0);
    line += ",\"cur_gameloop\":" + std::to_string(t + 1) + ",\"layout\":" + terrain_json_ +
            ",\"layout_name\":" + JsonString(L.name()) +
            ",\"trial_id\":" + JsonString(config_.trial_id);
    for (int i = 0; i < n; ++i)
      line += ",\"player_" + std::to_string(i) + "_id\":" + JsonString(seats_[i].player_id);
    for (int i = 0; i < n; ++i)
      line += ",\"player_" + std::to_string(i) + "_is_human\":" +
              (seats_[i].kind == SeatKind::kHuman ? "true" : "false");
    line += ",\"t\":" + std::to_string(t);
    AppendStepDetail(line, "joint_action_codes", joint, r, n);
    line += ",\"agent_deadline_missed\":";
    line += any_miss ? "true" : "false";
    line += ",\"tick_late_ms\":";
    AppendNumber(line, std::round(late_ms * 1000.0) / 1000.0);
    line += ",\"old_dynamics\":";
    line += L.old_dynamics() ? "true" : "false";
    line += ",\"horizon\":" + std::to_string(config_.horizon) +
            ",\"tick_ms\":" + std::to_string(config_.tick_ms) +
            ",\"seed\":" + std::to_string(config_.seed) + "}";
    config_.recorder->Step(line);
  }

  std::string plain = "{\"type\":\"state\",\"game_id\":" + JsonString(config_.id) +
                      ",\"timestep\":" + std::to_string(state_.timestep) + ",\"state\":";
  ov::AppendStateJson(plain, L, state_, ov::StateFormat::kPackage);
  plain += ",\"score\":";
  AppendNumber(plain, score_);
  plain += ",\"reward\":";
  AppendNumber(plain, reward);
  plain += ",\"steps_left\":" + std::to_string(steps_left) + ",\"time_left\":";
  AppendNumber(plain, time_left);
  std::string detailed;
  bool any_detail = std::any_of(viewers_.begin(), viewers_.end(),
                                [](const ViewerEntry& v) { return v.detail; });
  if (any_detail) {
    detailed = plain;
    AppendStepDetail(detailed, "joint_action", joint, r, n);
    detailed += '}';
  }
  plain += '}';
  Broadcast(plain, detailed, false);

  if (state_.timestep >= config_.horizon) {
    Finish("horizon", nullptr);
  } else {
    BeginAgents();
  }
}

void Game::Broadcast(const std::string& plain, const std::string& detailed, bool control) {
  std::shared_ptr<const std::string> p, d;
  for (auto& v : viewers_) {
    if (v.detail && !detailed.empty()) {
      if (!d) d = std::make_shared<const std::string>(detailed);
      v.viewer->Send(d, control);
    } else {
      if (!p) p = std::make_shared<const std::string>(plain);
      v.viewer->Send(p, control);
    }
  }
}

void Game::Finish(const std::string& reason, const Viewer* leaver, const std::string& record_reason) {
  if (phase_ == Phase::kOver) return;
  const bool was_running = phase_ == Phase::kRunning;
  phase_ = Phase::kOver;
  over_reason_ = reason;
  auto message = [&](const std::string& why) {
    std::string out = "{\"type\":\"game_over\",\"game_id\":" + JsonString(config_.id) +
                      ",\"reason\":\"" + why + "\",\"timestep\":" +
                      std::to_string(state_.timestep) + ",\"score\":";
    AppendNumber(out, score_);
    out += ",\"next\":\"lobby\"}";
    return std::make_shared<const std::string>(out);
  };
  std::shared_ptr<const std::string> main = message(reason);
  std::shared_ptr<const std::string> partner;
  std::vector<std::pair<std::shared_ptr<Viewer>, std::shared_ptr<const std::string>>> out;
  for (auto& v : viewers_) {
    if (reason == "left" && v.viewer.get() != leaver) {
      if (!partner) partner = message("partner_left");
      out.emplace_back(v.viewer, partner);
    } else {
      out.emplace_back(v.viewer, main);
    }
  }
  // The game holds its viewers no longer (a viewer's session holds the game: no cycle outlives
  // the game); game_over still reaches them through `out`.
  viewers_.clear();
  const std::string kinds = SeatKindsText();
  log::Info("game_end", {{"game", config_.id}, {"layout", config_.layout->name()}, {"seats", kinds},
                         {"reason", record_reason.empty() ? reason : record_reason},
                         {"steps", state_.timestep}, {"score", score_},
                         {"recorded", config_.recorder != nullptr},
                         {"deadline_misses", deadline_misses_}, {"late_ticks", late_ticks_}});
  // game_over goes out only once the replay is durable (file and folder fsync'd).
  auto send = [out = std::move(out), delivered = std::move(on_delivered)] {
    for (const auto& [viewer, msg] : out) viewer->Send(msg, true);
    if (delivered) delivered();
  };
  if (config_.recorder) {
    std::shared_ptr<Recorder> rec = std::move(config_.recorder);
    rec->End(record_reason.empty() ? reason : record_reason, state_.timestep, score_, std::move(send));
  } else {
    send();
  }
  if (config_.metrics && was_running) {
    config_.metrics->games_finished.fetch_add(1, std::memory_order_relaxed);
    config_.metrics->games_live.fetch_sub(1, std::memory_order_relaxed);
  }
  if (on_over) on_over(*this);
}

void Game::End(const std::string& reason) {
  Finish(reason, nullptr);
}

bool Game::RemoveViewer(const Viewer* viewer, bool send_left) {
  auto it = std::find_if(viewers_.begin(), viewers_.end(),
                         [&](const ViewerEntry& e) { return e.viewer.get() == viewer; });
  if (it == viewers_.end()) return false;
  const bool player = !it->seats.empty();
  if (player && phase_ != Phase::kOver) {
    // The leaver hears `left` only if it asked to leave (a dropped connection hears nothing).
    std::shared_ptr<Viewer> keep = it->viewer;
    if (!send_left) viewers_.erase(it);
    Finish("left", keep.get(), send_left ? "leave" : "disconnect");
    if (send_left) {
      auto again = std::find_if(viewers_.begin(), viewers_.end(),
                                [&](const ViewerEntry& e) { return e.viewer.get() == viewer; });
      if (again != viewers_.end()) viewers_.erase(again);
    }
    return true;
  }
  viewers_.erase(it);
  if (phase_ != Phase::kOver && viewers_.empty()) Finish("aborted", nullptr);
  return true;
}

}  // namespace goat::server
