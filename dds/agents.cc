#include "dds/agents.h"

#include <dds/dds.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <thread>

#include "agents/agent.h"
#include "agents/nn/gemm.h"
#include "dds/entities.h"
#include "game/check.h"
#include "game/overcooked.h"
#include "game/rng.h"
#include "game/state_json.h"
#include "goat_dds.h"

namespace goat::dds {

namespace ov = goat::overcooked;

namespace {

dds_qos_t* Qos(int depth) { return dds::Qos(depth, false, DDS_MSECS(100)); }

}  // namespace

// ---- server side ----

AgentClient::AgentClient(Domain& domain) : domain_(domain) {
  dds_qos_t* q = Qos(8);
  writer_ = dds_create_writer(domain.participant(), domain.request_topic(), q, nullptr);
  Check(writer_, "create request writer");
  reply_reader_ = dds_create_reader(domain.participant(), domain.reply_topic(), q, nullptr);
  Check(reply_reader_, "create reply reader");
  dds_delete_qos(q);
  dds_qos_t* h = Qos(1);
  heartbeat_reader_ = dds_create_reader(domain.participant(), domain.heartbeat_topic(), h, nullptr);
  Check(heartbeat_reader_, "create heartbeat reader");
  dds_delete_qos(h);
  waitset_ = dds_create_waitset(domain.participant());
  Check(waitset_, "create waitset");
  const dds_entity_t c1 = dds_create_readcondition(reply_reader_, DDS_ANY_STATE);
  const dds_entity_t c2 = dds_create_readcondition(heartbeat_reader_, DDS_ANY_STATE);
  Check(dds_waitset_attach(waitset_, c1, reply_reader_), "attach");
  Check(dds_waitset_attach(waitset_, c2, heartbeat_reader_), "attach");
  thread_ = std::thread([this] { Loop(); });
}

AgentClient::~AgentClient() {
  stop_ = true;
  dds_waitset_set_trigger(waitset_, true);
  thread_.join();
  dds_delete(waitset_);
  dds_delete(writer_);
  dds_delete(reply_reader_);
  dds_delete(heartbeat_reader_);
}

uint64_t AgentClient::Request(const std::string& game_id, int seat, uint64_t seq,
                              const std::string& agent, const std::string& layout,
                              bool old_dynamics, const std::string& state_json,
                              int64_t deadline_us) {
  goat_dds_AgentRequest r{};
  Copy(r.game_id, game_id);
  r.seat = seat;
  r.seq = seq;
  Copy(r.agent, agent);
  Copy(r.layout, layout);
  r.old_dynamics = old_dynamics;
  r.state_json = const_cast<char*>(state_json.c_str());
  r.deadline_us = deadline_us;
  r.sent_us = NowUs();
  {
    std::lock_guard<std::mutex> lock(mu_);
    Pending& p = pending_[{game_id, seat}];
    p.seq = seq;
    p.sent_us = r.sent_us;
    p.reply.reset();
  }
  Check(dds_write(writer_, &r), "write request");
  return seq;
}

std::optional<Reply> AgentClient::Poll(const std::string& game_id, int seat, uint64_t seq) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = pending_.find({game_id, seat});
  if (it == pending_.end() || it->second.seq != seq || !it->second.reply) return std::nullopt;
  std::optional<Reply> r = std::move(it->second.reply);
  it->second.reply.reset();
  it->second.seq = ~uint64_t{0};  // taken
  return r;
}

std::optional<Reply> AgentClient::Wait(const std::string& game_id, int seat, uint64_t seq,
                                       int64_t timeout_us) {
  std::unique_lock<std::mutex> lock(mu_);
  const auto key = std::make_pair(game_id, seat);
  cv_.wait_for(lock, std::chrono::microseconds(timeout_us), [&] {
    auto it = pending_.find(key);
    return it != pending_.end() && it->second.seq == seq && it->second.reply.has_value();
  });
  auto it = pending_.find(key);
  if (it == pending_.end() || it->second.seq != seq || !it->second.reply) return std::nullopt;
  std::optional<Reply> r = std::move(it->second.reply);
  it->second.reply.reset();
  it->second.seq = ~uint64_t{0};
  return r;
}

void AgentClient::Forget(const std::string& game_id) {
  std::lock_guard<std::mutex> lock(mu_);
  for (auto it = pending_.begin(); it != pending_.end();)
    it = it->first.first == game_id ? pending_.erase(it) : std::next(it);
}

std::map<std::string, std::vector<std::string>> AgentClient::Workers(int within_ms) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::map<std::string, std::vector<std::string>> out;
  const int64_t now = NowUs();
  for (const auto& [name, w] : workers_)
    if (now - w.first <= int64_t{within_ms} * 1000) out[name] = w.second;
  return out;
}

bool AgentClient::Served(const std::string& agent, int within_ms) const {
  for (const auto& [name, agents] : Workers(within_ms))
    if (std::find(agents.begin(), agents.end(), agent) != agents.end()) return true;
  return false;
}

void AgentClient::Loop() {
  while (!stop_) {
    dds_attach_t triggered[2];
    dds_waitset_wait(waitset_, triggered, 2, DDS_MSECS(200));
    if (stop_) break;
    TakeAll<goat_dds_AgentReply, 64>(
        reply_reader_, [&](const std::vector<const goat_dds_AgentReply*>& replies) {
          const int64_t now = NowUs();
          {
            std::lock_guard<std::mutex> lock(mu_);
            for (const goat_dds_AgentReply* r : replies) {
              if (r->action < 0 || r->action > 5 || r->seat < 0 || r->seat > 8) {
                ++malformed_;
                continue;
              }
              auto it = pending_.find({Str(r->game_id), r->seat});
              if (it == pending_.end() || it->second.seq != r->seq) {
                ++late_;  // a reply nobody waits for (late, duplicate, another server's)
                continue;
              }
              if (it->second.reply) continue;  // a second worker answered too: the first wins
              Reply rep;
              rep.action = r->action;
              rep.log_prob = r->log_prob;
              rep.latency_us = r->latency_us;
              rep.worker = Str(r->worker);
              rep.round_trip_us = now - it->second.sent_us;
              it->second.reply = std::move(rep);
            }
          }
          cv_.notify_all();
        });
    TakeAll<goat_dds_WorkerHeartbeat, 64>(
        heartbeat_reader_, [&](const std::vector<const goat_dds_WorkerHeartbeat*>& beats) {
          std::lock_guard<std::mutex> lock(mu_);
          for (const goat_dds_WorkerHeartbeat* h : beats) {
            if (h->protocol != kProtocol || h->agents._length > 256) {
              ++malformed_;
              continue;
            }
            std::vector<std::string> agents;
            for (uint32_t k = 0; k < h->agents._length; ++k)
              agents.push_back(Str(h->agents._buffer[k]));
            const std::string name = Str(h->worker);
            const int64_t now = NowUs();
            if (!workers_.count(name) && workers_.size() >= 1024) {
              // Bounded (issue 28 item 3): workers silent for a minute go; then the longest silent.
              for (auto w = workers_.begin(); w != workers_.end();)
                w = now - w->second.first > 60'000'000 ? workers_.erase(w) : std::next(w);
              if (workers_.size() >= 1024)
                workers_.erase(std::min_element(workers_.begin(), workers_.end(), [](const auto& a, const auto& b) {
                  return a.second.first < b.second.first;
                }));
            }
            workers_[name] = {now, std::move(agents)};
          }
        });
  }
}

// ---- worker side ----

struct AgentWorker::Seat {
  int64_t last_us = 0;  // its last request
  std::unique_ptr<agents::Agent> agent;
  std::shared_ptr<const ov::Layout> layout;
  std::string agent_name, layout_name;
  bool old_dynamics = false;
  Rng rng;
};

AgentWorker::AgentWorker(Domain& domain, std::string name, std::vector<std::string> agents)
    : domain_(domain), name_(std::move(name)), agents_(std::move(agents)) {
  if (name_.empty() || name_.size() > 64) throw InputError("worker name: 1 to 64 characters");
  for (const auto& a : agents_)
    agents::MakeAgent(a);  // an unknown agent fails here, not per request
  dds_qos_t* q = Qos(8);
  request_reader_ = dds_create_reader(domain.participant(), domain.request_topic(), q, nullptr);
  Check(request_reader_, "create request reader");
  reply_writer_ = dds_create_writer(domain.participant(), domain.reply_topic(), q, nullptr);
  Check(reply_writer_, "create reply writer");
  dds_delete_qos(q);
  dds_qos_t* h = Qos(1);
  heartbeat_writer_ = dds_create_writer(domain.participant(), domain.heartbeat_topic(), h, nullptr);
  Check(heartbeat_writer_, "create heartbeat writer");
  dds_delete_qos(h);
}

AgentWorker::~AgentWorker() {
  dds_delete(request_reader_);
  dds_delete(reply_writer_);
  dds_delete(heartbeat_writer_);
}

WorkerStats AgentWorker::stats() const {
  return {served_.load(), malformed_.load(), ignored_.load()};
}

void AgentWorker::Heartbeat() {
  goat_dds_WorkerHeartbeat h{};
  Copy(h.worker, name_);
  h.protocol = kProtocol;
  std::vector<std::array<char, 129>> names(agents_.size());
  for (size_t i = 0; i < agents_.size(); ++i) {
    const size_t n = std::min<size_t>(agents_[i].size(), 128);
    std::memcpy(names[i].data(), agents_[i].data(), n);
    names[i][n] = '\0';
  }
  h.agents._length = h.agents._maximum = static_cast<uint32_t>(names.size());
  h.agents._buffer = reinterpret_cast<char(*)[129]>(names.data());
  h.agents._release = false;
  h.requests_served = served_.load();
  h.malformed = malformed_.load();
  h.at_us = NowUs();
  {
    std::lock_guard<std::mutex> lock(beat_mu_);
    h.rollouts = rollout_threads_ > 0;
    h.threads = rollout_threads_;
    h.orders_done = orders_done_ ? orders_done_() : 0;
  }
  Copy(h.gemm, nn::GemmKernel());
  dds_write(heartbeat_writer_, &h);
}

void AgentWorker::Run() {
  const dds_entity_t ws = dds_create_waitset(domain_.participant());
  const dds_entity_t cond = dds_create_readcondition(request_reader_, DDS_ANY_STATE);
  dds_waitset_attach(ws, cond, request_reader_);
  std::map<std::pair<std::string, bool>, std::shared_ptr<const ov::Layout>> layouts;
  // Heartbeats on a thread of their own: a worker busy with requests or rollouts still beats.
  std::thread beats([this] {
    while (!stop_) {
      Heartbeat();
      for (int i = 0; i < 20 && !stop_; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  });
  while (!stop_) {
    dds_attach_t triggered[1];
    dds_waitset_wait(ws, triggered, 1, DDS_MSECS(100));
    TakeAll<goat_dds_AgentRequest, 32>(
        request_reader_, [&](const std::vector<const goat_dds_AgentRequest*>& requests) {
          for (const goat_dds_AgentRequest* r : requests) {
            const std::string agent = Str(r->agent), layout = Str(r->layout),
                              game = Str(r->game_id);
            if (std::find(agents_.begin(), agents_.end(), agent) == agents_.end()) {
              ++ignored_;  // another worker's agent
              continue;
            }
            const int64_t start = NowUs();
            try {
              if (game.empty() || r->seat < 0 || r->seat > 8 || !r->state_json)
                throw InputError("bad request");
              const auto key = std::make_pair(game, static_cast<int>(r->seat));
              if (!seats_.count(key) && seats_.size() >= kMaxSeats) {
                // Full: seats idle for a minute go (their games ended). A flood of made-up games
                // never evicts a seat that is playing: while the table is full of active seats, a
                // new one is refused (ignored and counted) instead.
                for (auto s = seats_.begin(); s != seats_.end();)
                  s = !s->second || start - s->second->last_us > 60'000'000 ? seats_.erase(s) : std::next(s);
                if (seats_.size() >= kMaxSeats) {
                  ++ignored_;
                  continue;
                }
              }
              auto& slot = seats_[key];
              if (!slot || r->seq == 0 || slot->agent_name != agent ||
                  slot->layout_name != layout || slot->old_dynamics != r->old_dynamics) {
                if (!ov::BundledLayoutText(layout)) throw InputError("unknown layout");
                auto& L = layouts[{layout, r->old_dynamics}];
                if (!L) {
                  ov::LayoutOptions opts;
                  opts.old_dynamics = r->old_dynamics;
                  L = std::make_shared<const ov::Layout>(ov::Layout::Load(layout, opts));
                }
                if (r->seat >= L->num_players()) throw InputError("seat out of range");
                auto s = std::make_unique<Seat>();
                s->agent = agents::MakeAgent(agent);
                s->layout = L;
                s->agent_name = agent;
                s->layout_name = layout;
                s->old_dynamics = r->old_dynamics;
                uint64_t h = 1469598103934665603ull;
                for (unsigned char c : game) h = (h ^ c) * 1099511628211ull;
                s->rng = Rng(h ^ static_cast<uint64_t>(r->seat));
                s->agent->Reset(*L, r->seat);
                slot = std::move(s);
              }
              slot->last_us = start;
              const ov::State state = ov::StateFromJson(*slot->layout, r->state_json, "request");
              const int action = slot->agent->Act(state, slot->rng);
              goat_dds_AgentReply rep{};
              Copy(rep.game_id, game);
              rep.seat = r->seat;
              rep.seq = r->seq;
              rep.action = action;
              rep.log_prob = std::nan("");
              rep.latency_us = static_cast<double>(NowUs() - start);
              Copy(rep.worker, name_);
              dds_write(reply_writer_, &rep);
              ++served_;
            } catch (const std::exception&) {
              ++malformed_;  // ignored and counted (a bad state, layout or seat)
            }
          }
        });
  }
  beats.join();
  dds_delete(ws);
}

}  // namespace goat::dds
