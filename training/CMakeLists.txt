# goat_training: rollouts, MAPPO and the population methods.
goat_add_library(goat_training
  SOURCES
    ppo.cc
    config.cc
    buffer.cc
    partners.cc
    rollout.cc
    shards.cc
    mappo.cc
    trainer.cc
    evaluation.cc
    stages.cc
    run.cc
    self_play.cc
    population.cc
    comedi.cc
    vae.cc
    latent.cc
    methods.cc
    cooperator.cc
    pipeline.cc
    report.cc
    human_data.cc
    bc.cc
  DEPS goat_agents nlohmann_json::nlohmann_json ZLIB::ZLIB)
target_compile_definitions(goat_training PRIVATE GOAT_PRESET_DIR="${CMAKE_CURRENT_SOURCE_DIR}/presets")

# The small games' methods, each its own library on top of the platform.
add_subdirectory(cmg)
add_subdirectory(crg)
# Rollouts on DDS workers, on top of the platform and dds/.
add_subdirectory(remote)
