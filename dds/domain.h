// The DDS domain of goat-overcooked (Debian cyclonedds-dev, types from goat_dds.idl by idlc): one
// participant on a domain id with the given configuration (by default loopback only: no multicast,
// peer 127.0.0.1) and the topics of the remote agents, the workers' heartbeats and the trainer's
// rollouts. Depends on the engine and the agents only.
#pragma once

#include <cstdint>
#include <string>

namespace goat::dds {

// The Cyclone DDS configuration of one machine: loopback only, no multicast (as
// ../shared/config/cyclonedds-loopback.xml).
std::string LoopbackConfig();
// The version of the types' meaning: heartbeats of another protocol are not used.
constexpr int kProtocol = 2;
// Steady clock, microseconds (the deadline's clock; the server and its workers on one machine
// share it; across machines only the server compares against it).
int64_t NowUs();

class Domain {
 public:
  // config: Cyclone DDS XML; "" uses LoopbackConfig(). Throws InputError if DDS cannot start.
  explicit Domain(int domain_id, const std::string& config = "");
  ~Domain();
  Domain(const Domain&) = delete;
  Domain& operator=(const Domain&) = delete;
  int domain_id() const { return domain_id_; }
  int32_t participant() const { return participant_; }
  int32_t request_topic() const { return request_topic_; }
  int32_t reply_topic() const { return reply_topic_; }
  int32_t heartbeat_topic() const { return heartbeat_topic_; }
  int32_t weights_topic() const { return weights_topic_; }
  int32_t order_topic() const { return order_topic_; }
  int32_t result_topic() const { return result_topic_; }

 private:
  int domain_id_;
  int32_t domain_ = 0, participant_ = 0, request_topic_ = 0, reply_topic_ = 0, heartbeat_topic_ = 0;
  int32_t weights_topic_ = 0, order_topic_ = 0, result_topic_ = 0;
};

}  // namespace goat::dds
