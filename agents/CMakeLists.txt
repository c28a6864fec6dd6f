# goat_agents: networks, policies, scripted agents, checkpoints (arrives with issue 3).
goat_add_library(goat_agents DEPS goat_game)
