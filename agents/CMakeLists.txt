# goat_agents: networks on Eigen (nn/), policies, scripted agents and checkpoints.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
goat_add_library(goat_agents
  SOURCES
    nn/tensor.cc
    nn/module.cc
    nn/layers.cc
    nn/heads.cc
    nn/optim.cc
    nn/safetensors.cc
    policy.cc
    scripted.cc
    registry.cc
    eval.cc
    checkpoint.cc
    reaching.cc
  DEPS goat_game Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
