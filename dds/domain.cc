#include "dds/domain.h"

#include <dds/dds.h>

#include <chrono>

#include "dds/entities.h"
#include "game/check.h"
#include "goat_dds.h"

namespace goat::dds {

namespace {

constexpr const char* kRequestTopic = "goat_agent_request";
constexpr const char* kReplyTopic = "goat_agent_reply";
constexpr const char* kHeartbeatTopic = "goat_worker_heartbeat";
constexpr const char* kWeightsTopic = "goat_policy_weights";
constexpr const char* kOrderTopic = "goat_rollout_order";
constexpr const char* kResultTopic = "goat_rollout_result";

}  // namespace

std::string LoopbackConfig() {
  return "<CycloneDDS><Domain Id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\" "
         "multicast=\"false\"/>"
         "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
         "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>50</"
         "MaxAutoParticipantIndex>"
         "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>";
}

int64_t NowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

Domain::Domain(int domain_id, const std::string& config) : domain_id_(domain_id) {
  if (domain_id < 0 || domain_id > 230) throw InputError("DDS domain id must be 0..230");
  const std::string xml = config.empty() ? LoopbackConfig() : config;
  domain_ = dds_create_domain(static_cast<dds_domainid_t>(domain_id), xml.c_str());
  // An existing domain of this process is fine (several clients or workers share it).
  if (domain_ < 0 && domain_ != DDS_RETCODE_PRECONDITION_NOT_MET) Check(domain_, "create domain");
  participant_ = dds_create_participant(static_cast<dds_domainid_t>(domain_id), nullptr, nullptr);
  Check(participant_, "create participant");
  request_topic_ =
      dds_create_topic(participant_, &goat_dds_AgentRequest_desc, kRequestTopic, nullptr, nullptr);
  Check(request_topic_, "create topic goat_agent_request");
  reply_topic_ =
      dds_create_topic(participant_, &goat_dds_AgentReply_desc, kReplyTopic, nullptr, nullptr);
  Check(reply_topic_, "create topic goat_agent_reply");
  heartbeat_topic_ = dds_create_topic(participant_, &goat_dds_WorkerHeartbeat_desc, kHeartbeatTopic,
                                      nullptr, nullptr);
  Check(heartbeat_topic_, "create topic goat_worker_heartbeat");
  weights_topic_ =
      dds_create_topic(participant_, &goat_dds_PolicyWeights_desc, kWeightsTopic, nullptr, nullptr);
  Check(weights_topic_, "create topic goat_policy_weights");
  order_topic_ =
      dds_create_topic(participant_, &goat_dds_RolloutOrder_desc, kOrderTopic, nullptr, nullptr);
  Check(order_topic_, "create topic goat_rollout_order");
  result_topic_ =
      dds_create_topic(participant_, &goat_dds_RolloutResult_desc, kResultTopic, nullptr, nullptr);
  Check(result_topic_, "create topic goat_rollout_result");
}

Domain::~Domain() {
  dds_delete(participant_);
  if (domain_ > 0) dds_delete(domain_);
}

}  // namespace goat::dds
