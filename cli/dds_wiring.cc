#include "cli/dds_wiring.h"

#include "game/check.h"
#include "game/state_json.h"
#include "server/core/limits.h"
#include "server/core/log.h"

namespace goat::cli {

namespace {

class RemoteAgent final : public server::SeatAgent {
 public:
  RemoteAgent(dds::AgentClient& client, std::string agent)
      : client_(client), agent_(std::move(agent)), key_("s" + server::RandomHex128()) {}
  ~RemoteAgent() override { client_.Forget(key_); }
  std::string name() const override { return "dds:" + agent_; }
  void Reset(const overcooked::Layout& layout, int seat) override {
    layout_ = &layout;
    seat_ = seat;
    seq_ = 0;
    began_ = false;
  }
  void Begin(const overcooked::State& state) override {
    if (began_) ++seq_;
    began_ = true;
    ready_.reset();
    client_.Request(key_, seat_, seq_, agent_, layout_->name(), layout_->old_dynamics(),
                    overcooked::StateToJson(*layout_, state), dds::NowUs() + 1000000);
  }
  std::optional<int> Ready() const override {
    if (!ready_) {
      if (auto r = client_.Poll(key_, seat_, seq_)) {
        ready_ = r->action;
        compute_ms_ = r->round_trip_us / 1000.0;
      }
    }
    return ready_;
  }
  double compute_ms() const override { return compute_ms_; }

 private:
  dds::AgentClient& client_;
  std::string agent_, key_;
  const overcooked::Layout* layout_ = nullptr;
  int seat_ = 0;
  uint64_t seq_ = 0;
  bool began_ = false;
  mutable std::optional<int> ready_;
  mutable double compute_ms_ = -1;
};

}  // namespace

std::unique_ptr<server::SeatAgent> MakeRemoteAgent(dds::AgentClient& client, const std::string& agent) {
  return std::make_unique<RemoteAgent>(client, agent);
}

server::AgentFactory DdsAgentFactory(dds::AgentClient& client) {
  auto embedded = server::EmbeddedAgentFactory();
  return [&client, embedded](const std::string& name, uint64_t seed) -> std::unique_ptr<server::SeatAgent> {
    if (name.rfind("dds:", 0) == 0) {
      const std::string agent = name.substr(4);
      if (agent.empty()) throw InputError("agent 'dds:' names no agent");
      if (!client.Served(agent))
        server::log::Warn("dds_agent_unserved", {{"agent", agent}, {"note", "no worker advertises it now; STAY until one does"}});
      return MakeRemoteAgent(client, agent);
    }
    return embedded(name, seed);
  };
}

}  // namespace goat::cli
