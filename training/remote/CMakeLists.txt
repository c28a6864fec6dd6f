# goat_training_remote: the trainer's rollouts on DDS workers (issue 18) — orders and results
# between the IDL types and the trainer's shards and buffer, their transport, the collector the
# trainer is given as its RolloutCollector, and what a rollout worker runs. The platform
# (goat_training) knows nothing of it.
goat_add_library(goat_training_remote
  SOURCES
    planes.cc
    wire.cc
    transport.cc
    weights.cc
    collector.cc
    worker.cc
  DEPS goat_training goat_dds nlohmann_json::nlohmann_json)
