# goat_cmg: every method of the paper on the Cooperative Matrix Game (algorithms §3.1).
goat_add_library(goat_cmg
  SOURCES
    methods.cc
  DEPS goat_training nlohmann_json::nlohmann_json)
