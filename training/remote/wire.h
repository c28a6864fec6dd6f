// Rollout orders and results on the wire (issue 18): between the IDL types of dds/goat_dds.idl and
// the trainer's own (training/shards.h: a ShardOrder with its RolloutOptions; a ShardOutput with
// its TrajectoryBuffer), directly: each field list and bound check exists once, here, and the
// buffer's arrays travel by its own description (TrajectoryBuffer::ForEach…).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "dds/entities.h"
#include "goat_dds.h"
#include "training/shards.h"

namespace goat::training::remote {

// ---- orders --------------------------------------------------------------------------------------

// Where an order goes and which learner weights it needs.
struct OrderAddress {
  std::string run;
  uint64_t job = 0;
  int shard = 0, attempt = 0;
  std::string worker;
  std::string policy;  // the learner's weights key ("": no learner seat)
  uint64_t policy_version = 0;
};

// Writes the order of job.orders[address.shard] (the plan's seats and latents, the start states as
// to_dict() JSON, the rollout options) with the partners as described.
void WriteOrder(dds_entity_t writer, const OrderAddress& address, const CollectJob& job,
                const std::vector<goat_dds_PartnerSpec>& partners);

// An order as a worker keeps it until the weights it needs are there: its address, the layout, the
// partners to build, and the shard in the trainer's own types.
struct WorkOrder {
  OrderAddress address;
  std::string layout;
  bool old_dynamics = false;
  int steps = 0;
  std::vector<goat_dds_PartnerSpec> partners;
  ShardOrder order;                 // index, first environment, seed, the plan's seats and latents
  std::vector<std::string> starts;  // per environment a to_dict() start state, or none
  RolloutOptions options;
};
// A received order, checked (every array the length its header implies, seats naming a partner
// or the learner, known partner kinds); nullopt when it is malformed.
std::optional<WorkOrder> ReadOrder(const goat_dds_RolloutOrder& o);

// ---- results -------------------------------------------------------------------------------------

// Writes a shard's result (the trajectories in the buffer's layout, the planes packed, the
// environments' outcomes); with `error` set, only the address and the error.
void WriteResult(dds_entity_t writer, const OrderAddress& address, const ShardOutput* output, int width, int height,
                 double compute_s, const std::string& error);

// A received result as the trainer's shard output, checked against what was ordered (the columns
// the plan's learner seats give, the episode length, the layout's size, the networks' sizes, every
// array's length) before its planes are unpacked. Throws InputError naming what differs.
ShardOutput ReadResult(const goat_dds_RolloutResult& r, const ShardOrder& order, const CollectJob& job);

}  // namespace goat::training::remote
