# goat_crg: every method of the paper on the Cooperative Reaching Game (algorithms §3.2), one file
# per concern: settings, network, episodes and PPO, populations, VAE, cooperators, reproduction.
goat_add_library(goat_crg
  SOURCES
    options.cc
    net.cc
    episodes.cc
    population.cc
    vae.cc
    cooperator.cc
    reproduce.cc
  DEPS goat_training nlohmann_json::nlohmann_json)
