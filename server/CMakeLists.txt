# server/core: games, tick loop, lobby, protocol, replays — no sockets (unit-tested with a fake
# clock). server/net: Boost.Beast HTTP + WebSocket. server/render: OpenCV replays and videos.
goat_add_library(goat_server_core
  SOURCES
    core/protocol.cc
    core/metrics.cc
    core/game.cc
    core/config.cc
    core/replay.cc
    core/lobby.cc
    core/session.cc
  DEPS goat_agents goat_game nlohmann_json::nlohmann_json Threads::Threads)
