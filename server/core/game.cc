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
  void Begin(const ov::State& state) override {
    const auto start = Clock::now();
    ready_ = agent_->Act(state, rng_);
    compute_ms_ = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
  }
  std::optional<int> Ready() const override { return ready_; }
  double compute_ms() const override { return compute_ms_; }

 private:
  std::unique_ptr<agents::Agent> agent_;
  Rng rng_;
  std::optional<int> ready_;
  double compute_ms_ = -1;
};

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

}  // namespace

std::unique_ptr<SeatAgent> MakeEmbeddedAgent(std::unique_ptr<agents::Agent> agent, uint64_t seed) {
  return std::make_unique<EmbeddedAgent>(std::move(agent), seed);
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
    s.join_key = seats[i].join_key;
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

bool Game::open_to_anyone() const {
  return phase_ == Phase::kWaiting && std::any_of(seats_.begin(), seats_.end(), [](const Seat& s) {
           return s.kind == SeatKind::kOpen && s.join_key.empty();
         });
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
               const std::string& player_id, const std::string& key) {
  if (phase_ == Phase::kOver) return -1;
  int chosen = -1;
  if (!key.empty()) {
    // A keyed seat (a plan's participant): joinable while the game waits, and again while it is
    // paused for that seat's dropped player; a second connection with the key takes the seat over.
    for (size_t i = 0; i < seats_.size() && chosen < 0; ++i) {
      const Seat& s = seats_[i];
      if (!s.join_key.empty() && ConstantTimeEqual(s.join_key, key) && (!seat || *seat == static_cast<int>(i)))
        chosen = static_cast<int>(i);
    }
    if (chosen < 0) return -1;
    if (seats_[chosen].kind != SeatKind::kOpen) {  // take-over: the old connection is superseded
      for (auto it = viewers_.begin(); it != viewers_.end(); ++it) {
        auto& seats = it->seats;
        if (std::find(seats.begin(), seats.end(), chosen) == seats.end()) continue;
        std::shared_ptr<Viewer> old = it->viewer;
        viewers_.erase(it);
        old->Superseded();
        break;
      }
      seats_[chosen].kind = SeatKind::kOpen;
    }
  } else {
    if (phase_ != Phase::kWaiting) return -1;
    auto joinable = [&](size_t i) { return seats_[i].kind == SeatKind::kOpen && seats_[i].join_key.empty(); };
    if (seat) {
      if (*seat >= 0 && *seat < static_cast<int>(seats_.size()) && joinable(*seat)) chosen = *seat;
    } else {
      for (size_t i = 0; i < seats_.size() && chosen < 0; ++i)
        if (joinable(i)) chosen = static_cast<int>(i);
    }
    if (chosen < 0) return -1;
  }
  seats_[chosen].kind = kind;
  if (seats_[chosen].join_key.empty() || seats_[chosen].player_id.empty()) seats_[chosen].player_id = player_id;
  ViewerEntry* v = FindViewer(viewer.get());
  if (!v) {
    viewers_.push_back({std::move(viewer), {}, detail});
    v = &viewers_.back();
  }
  v->seats.push_back(chosen);
  // Joined while running (a take-over): the newcomer needs the current state.
  if (phase_ == Phase::kRunning && !paused_) v->viewer->Send(
      std::make_shared<const std::string>(GameStartJson(v->seats, /*resumed=*/true)), true);
  return chosen;
}

void Game::AddSpectator(std::shared_ptr<Viewer> viewer) {
  if (FindViewer(viewer.get())) return;
  viewers_.push_back({std::move(viewer), {}, false});
  if (phase_ == Phase::kRunning) SendGameStart(viewers_.back());
}

std::string Game::GameStartJson(const std::vector<int>& you, bool resumed) const {
  const int steps_left = config_.horizon - state_.timestep;
  std::string out = "{\"type\":\"game_start\",\"game_id\":" + JsonString(config_.id) +
                    ",\"resumed\":" + (resumed ? "true" : "false") + ",\"layout\":" + layout_json_ + ",\"you\":[";
  for (size_t i = 0; i < you.size(); ++i) out += (i ? "," : "") + std::to_string(you[i]);
  out += "],\"colors\":[";
  static const char* kColors[] = {"blue", "green", "orange", "purple", "red"};
  for (size_t i = 0; i < seats_.size(); ++i) {
    out += i ? ",\"" : "\"";
    // Masked (a study): the AI partner wears green and the participant blue in every round,
    // whichever seat each has (spec §4.5).
    if (config_.masked) {
      out += seats_[i].kind == SeatKind::kAgent ? "green" : "blue";
    } else {
      out += kColors[i % 5];
    }
    out += '"';
  }
  out += "],\"seats\":[";
  for (size_t i = 0; i < seats_.size(); ++i) {
    static const char* kKinds[] = {"open", "human", "bot", "agent"};
    out += i ? ",{" : "{";
    out += "\"kind\":\"" + std::string(kKinds[static_cast<int>(seats_[i].kind)]) + "\"";
    // Masked (a study): no agent name reaches the participant.
    if (seats_[i].kind == SeatKind::kAgent && !config_.masked) out += ",\"agent\":" + JsonString(seats_[i].agent_name);
    out += '}';
  }
  out += "],\"horizon\":" + std::to_string(config_.horizon) +
         ",\"tick_ms\":" + std::to_string(config_.tick_ms) + ",\"sync\":\"" +
         (config_.lockstep ? "lockstep" : "realtime") + "\",\"countdown_ms\":" +
         std::to_string(config_.lockstep ? 0 : config_.countdown_ms);
  if (!config_.masked) out += ",\"seed\":" + std::to_string(config_.seed);
  out += ",\"state\":";
  ov::AppendStateJson(out, *config_.layout, state_, ov::StateFormat::kPackage);
  out += ",\"timestep\":" + std::to_string(state_.timestep) + ",\"score\":";
  AppendNumber(out, score_);
  out += ",\"steps_left\":" + std::to_string(steps_left) + ",\"time_left\":";
  AppendNumber(out, steps_left * config_.tick_ms / 1000.0);
  out += '}';
  return out;
}

void Game::SendGameStart(ViewerEntry& v) {
  v.viewer->Send(std::make_shared<const std::string>(GameStartJson(v.seats, false)), true);
}

void Game::Start(TimePoint now) {
  if (paused_) {
    if (!waiting_for_players()) Resume(now);
    return;
  }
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
  if (paused_) {
    ++dropped_inputs_;
    return ActionOutcome::kDropped;
  }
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
  if (now < t0_ || now < resume_at_) return drop();  // countdown: dropped, not queued
  if (t && *t < state_.timestep) {
    ++dropped_inputs_;
    return ActionOutcome::kStale;
  }
  auto cap = static_cast<size_t>(config_.queue_capacity);
  if (repeat ? !seat.queue.empty() : seat.queue.size() >= cap) return drop();
  seat.queue.push_back({action, repeat, now});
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
  if (HoldForStore(now)) return;
  DoStep(now, 0);
}

void Game::SendPendingState(TimePoint now) {
  if (!pending_state_) return;
  if (!config_.recorder || config_.recorder->Durable()) {
    Broadcast(pending_state_->first, pending_state_->second, false);
    pending_state_.reset();
    return;
  }
  if (!paused_) store_wait_ = now + std::chrono::milliseconds(1);  // ask again in a moment
}

bool Game::HoldForStore(TimePoint now) {
  if (!config_.recorder || config_.recorder->Durable()) {
    store_wait_.reset();
    store_hold_since_.reset();
    return false;
  }
  if (!store_hold_since_) {
    store_hold_since_ = now;
    ++store_waits_;
    if (config_.metrics) config_.metrics->store_waits.fetch_add(1, std::memory_order_relaxed);
  }
  if (config_.recorder->Failed() ||
      now - *store_hold_since_ >= std::chrono::milliseconds(config_.store_hold_limit_ms)) {
    // A step that cannot be made durable ends the round: never a game going on without it.
    log::Error("game_storage_failed", {{"game", config_.id},
                                       {"why", config_.recorder->Failed() ? "a step was not recorded"
                                                                          : "the store did not answer in time"}});
    store_wait_.reset();
    End("storage");
    return true;
  }
  store_wait_ = now + std::chrono::milliseconds(1);
  return true;
}

bool Game::LockstepComplete() const {
  for (const auto& s : seats_)
    if ((s.kind == SeatKind::kBot || s.kind == SeatKind::kHuman) && !s.lockstep_action) return false;
  return true;
}

std::optional<TimePoint> Game::NextWake() const {
  if (phase_ == Phase::kWaiting) return config_.join_deadline;
  if (phase_ != Phase::kRunning) return std::nullopt;
  if (paused_) return pause_deadline_;
  if (store_wait_) return store_wait_;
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
  SendPendingState(now);
  if (paused_) {
    if (now >= pause_deadline_) Finish("interrupted", nullptr);
    return;
  }
  if (config_.lockstep) {
    if (LockstepComplete()) {
      if (budget_wait_ && now < *budget_wait_) return;
      if (store_wait_ && now < *store_wait_) return;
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
  if (HoldForStore(now)) return;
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
  struct Input {
    const char* kind = "none";
    double age_ms = -1;
  } inputs[ov::kMaxPlayers];
  for (int i = 0; i < n; ++i) {
    Seat& s = seats_[i];
    int a = kStay;
    if (s.kind == SeatKind::kAgent) {
      inputs[i].kind = "agent";
      auto got = s.agent->Ready();
      if (got) {
        a = *got;
      } else {
        missed[i] = true;
      }
    } else if (config_.lockstep) {
      if (s.lockstep_action) {
        a = *s.lockstep_action;
        inputs[i].kind = "bot";
      }
      s.lockstep_action.reset();
    } else if (!s.queue.empty()) {
      const QueuedInput& q = s.queue.front();
      a = q.action;
      inputs[i].kind = q.repeat ? "repeat" : "key";
      inputs[i].age_ms = std::max(0.0, Ms(now - q.at));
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
    StepRecord rec;
    rec.layout = &L;
    rec.state = before;
    rec.num_players = n;
    std::copy(joint, joint + n, rec.joint.begin());
    rec.result = r;
    rec.t = t;
    rec.reward = reward;
    rec.score = score_;
    rec.time_left = time_left;
    rec.time_elapsed = config_.lockstep ? 0.0 : std::max(0.0, Ms(now - t0_) - paused_ms_) / 1000.0;
    rec.trial_id = config_.trial_id;
    rec.agent_deadline_missed = any_miss;
    rec.tick_late_ms = late_ms;
    rec.horizon = config_.horizon;
    rec.tick_ms = config_.tick_ms;
    rec.seed = config_.seed;
    for (int i = 0; i < n; ++i) {
      const Seat& s = seats_[i];
      rec.player_ids.push_back(s.player_id);
      rec.is_human.push_back(s.kind == SeatKind::kHuman);
      rec.input.push_back(inputs[i].kind);
      rec.input_age_ms.push_back(inputs[i].age_ms);
      rec.agent_ms.push_back(s.kind == SeatKind::kAgent ? s.agent->compute_ms() : -1.0);
    }
    config_.recorder->Step(rec);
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
  if (config_.recorder && !config_.recorder->Durable()) {
    pending_state_.emplace(std::move(plain), std::move(detailed));
    store_wait_ = now + std::chrono::milliseconds(1);
  } else {
    Broadcast(plain, detailed, false);
  }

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
  // A state held back for its step goes out with game_over, once the end (committed with that
  // step) is durable — unless the round ends because the store could not record it.
  if (pending_state_ && reason != "storage") {
    auto plain = std::make_shared<const std::string>(pending_state_->first);
    auto detailed = pending_state_->second.empty() ? plain : std::make_shared<const std::string>(pending_state_->second);
    for (auto& v : viewers_) out.emplace_back(v.viewer, v.detail ? detailed : plain);
  }
  pending_state_.reset();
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

void Game::OnClientEvent(const Viewer* viewer, const std::string& kind, const std::string& detail_json) {
  const ViewerEntry* v = FindViewer(viewer);
  if (!v || v->seats.empty() || !config_.recorder || phase_ == Phase::kOver) return;
  // Bounded: at most 500 events a game, details of at most 256 characters.
  if (++client_events_ > 500) return;
  const std::string& detail = detail_json.size() > 256 ? std::string() : detail_json;
  config_.recorder->Event("client_" + kind, "{\"t\":" + std::to_string(state_.timestep) + ",\"seat\":" +
                                                std::to_string(v->seats.front()) +
                                                (detail.empty() ? "" : ",\"detail\":" + detail) + "}");
}

void Game::Pause(TimePoint now) {
  if (paused_ || phase_ != Phase::kRunning) return;
  paused_ = true;
  ++pauses_;
  pause_started_ = now;
  // Pauses of one game share a budget of twice the grace period: dropping and rejoining again
  // and again cannot hold a game (and its slot) for ever.
  const double left = std::max(0.0, 2.0 * config_.pause_grace_ms - total_pause_ms_);
  pause_deadline_ = now + std::chrono::milliseconds(static_cast<int64_t>(std::min<double>(config_.pause_grace_ms, left)));
  grace_until_.reset();
  store_wait_.reset();
  log::Info("game_paused", {{"game", config_.id}, {"t", state_.timestep}, {"grace_ms", config_.pause_grace_ms}});
  if (config_.recorder) config_.recorder->Event("pause", "{\"t\":" + std::to_string(state_.timestep) + ",\"reason\":\"disconnect\"}");
  const std::string msg = "{\"type\":\"paused\",\"game_id\":" + JsonString(config_.id) +
                          ",\"reason\":\"partner_disconnected\",\"grace_ms\":" +
                          std::to_string(config_.pause_grace_ms) + "}";
  Broadcast(msg, "", true);
}

void Game::Resume(TimePoint now) {
  if (!paused_) return;
  paused_ = false;
  const auto countdown = std::chrono::milliseconds(config_.lockstep ? 0 : config_.countdown_ms);
  // The pause and the countdown after it are not game time.
  paused_ms_ += Ms(now - pause_started_) + static_cast<double>(countdown.count());
  total_pause_ms_ += Ms(now - pause_started_);
  resume_at_ = now + countdown;
  next_tick_ = resume_at_ + std::chrono::milliseconds(config_.lockstep ? config_.lockstep_timeout_ms : config_.tick_ms);
  log::Info("game_resumed", {{"game", config_.id}, {"t", state_.timestep}, {"paused_ms", std::round(Ms(now - pause_started_))}});
  if (config_.recorder)
    config_.recorder->Event("resume", "{\"t\":" + std::to_string(state_.timestep) + ",\"paused_ms\":" +
                                          std::to_string(static_cast<int64_t>(Ms(now - pause_started_))) + "}");
  for (auto& v : viewers_)
    v.viewer->Send(std::make_shared<const std::string>(GameStartJson(v.seats, /*resumed=*/true)), true);
  BeginAgents();
}

bool Game::RemoveViewer(const Viewer* viewer, bool send_left, std::optional<TimePoint> now) {
  auto it = std::find_if(viewers_.begin(), viewers_.end(),
                         [&](const ViewerEntry& e) { return e.viewer.get() == viewer; });
  if (it == viewers_.end()) return false;
  const bool player = !it->seats.empty();
  // A keyed human seat of a game that pauses: a dropped connection pauses the game for the grace
  // period; the player may join again with the key (spec §5.3).
  if (player && !send_left && now && config_.pause_grace_ms > 0 && phase_ != Phase::kOver &&
      std::all_of(it->seats.begin(), it->seats.end(), [&](int i) {
        return seats_[i].kind == SeatKind::kHuman && !seats_[i].join_key.empty();
      })) {
    for (int i : it->seats) {
      seats_[i].kind = SeatKind::kOpen;
      seats_[i].queue.clear();
    }
    viewers_.erase(it);
    if (phase_ == Phase::kRunning) Pause(*now);
    return true;
  }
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
