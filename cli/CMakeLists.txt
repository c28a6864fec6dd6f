# The single `goat` binary.
goat_add_executable(goat_cli
  OUTPUT_NAME goat
  SOURCES
    main.cc
    cmd_simulate.cc
    cmd_layouts.cc
    cmd_bench.cc
    cmd_agents.cc
    cmd_bench_nn.cc
    cmd_serve.cc
    cmd_render.cc
    cmd_bench_server.cc
    cmd_train.cc
    cmd_human.cc
    cmd_plot.cc
    cmd_bench_train.cc
    bench_common.cc
    files.cc
  DEPS goat_game goat_agents goat_server_core goat_server_net goat_server_render goat_plot goat_training CLI11::CLI11)
target_compile_definitions(goat_cli PRIVATE GOAT_TOOLS_DIR="${PROJECT_SOURCE_DIR}/tools"
                                             GOAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(goat_cli PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
