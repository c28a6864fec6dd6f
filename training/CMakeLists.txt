# goat_training: rollouts, MAPPO and the population methods (arrives with issue 5).
goat_add_library(goat_training DEPS goat_agents)
