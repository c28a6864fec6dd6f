# goat_server_core and the server's networked parts (arrive with issue 4).
goat_add_library(goat_server_core DEPS goat_agents)
