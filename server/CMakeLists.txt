find_package(spdlog REQUIRED)  # Debian libspdlog-dev (1.10, with libfmt-dev)
# server/core: games, tick loop, lobby, protocol, replays — no sockets (unit-tested with a fake
# clock). server/net: Boost.Beast HTTP + WebSocket. server/render: OpenCV replays and videos.
goat_add_library(goat_server_core
  SOURCES
    core/protocol.cc
    core/limits.cc
    core/workers.cc
    core/log.cc
    core/metrics.cc
    core/game.cc
    core/config.cc
    core/http.cc
    core/record.cc
    core/replay.cc
    core/lobby.cc
    core/session.cc
  DEPS goat_agents goat_game nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)
target_compile_definitions(goat_server_core PRIVATE
  GOAT_DEFAULT_STATIC_DIR="${PROJECT_SOURCE_DIR}/web_static")

# Boost.Beast translation units are slow to compile: they live only in this library.
find_package(Boost 1.74 REQUIRED)
goat_add_library(goat_server_net
  SOURCES
    net/server.cc
    net/listener.cc
    net/http_session.cc
    net/ws_connection.cc
    net/text_frame_stream.cc
    net/http_util.cc
    net/client.cc
    net/bot.cc
    net/load.cc
    net/abuse.cc
  DEPS goat_server_core Boost::boost Threads::Threads)
target_compile_definitions(goat_server_net PRIVATE
  BOOST_ASIO_NO_DEPRECATED BOOST_BEAST_USE_STD_STRING_VIEW)
# GCC 12 reports false null dereferences inside Asio's inlined scheduler code.
target_compile_options(goat_server_net PRIVATE -Wno-null-dereference)
# One precompiled Asio + Beast header for all of them (the server is split along Beast's examples:
# listener, HTTP session, WebSocket connection, text-frame stream, host).
target_precompile_headers(goat_server_net PRIVATE <utility> <boost/asio.hpp> <boost/beast.hpp>)

# server/render: replays to PNG/MP4 with OpenCV, the browser's sprites and frame rules.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
goat_add_library(goat_server_render
  SOURCES
    render/renderer.cc
    render/replay.cc
  DEPS goat_server_core ${OpenCV_LIBS})
target_include_directories(goat_server_render SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

# server/study: study configurations, assignment and the participant flow (routes on the core's
# route table, games through the lobby); server/store: the SQLite recording. Neither is known to
# server/core or server/net.
goat_add_library(goat_server_study
  SOURCES
    study/config.cc
    study/assignment.cc
    study/records.cc
    study/service.cc
    study/analysis.cc
  DEPS goat_server_core goat_server_store goat_agents nlohmann_json::nlohmann_json)
find_package(SQLite3 REQUIRED)  # Debian libsqlite3-dev
goat_add_library(goat_server_store
  SOURCES
    store/sqlite.cc
    store/store.cc
    store/export.cc
  DEPS goat_server_core SQLite::SQLite3 nlohmann_json::nlohmann_json Threads::Threads)
# A simulated participant (HTTP + WebSocket client) for the study tests and benchmark.
goat_add_library(goat_study_client
  SOURCES
    study/client.cc
  DEPS goat_server_study goat_server_net nlohmann_json::nlohmann_json)

