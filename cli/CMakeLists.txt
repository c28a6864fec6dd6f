# The CLI's joint between Cyclone DDS and the server (remote agents), a library for the tests.
goat_add_library(goat_cli_dds
  SOURCES dds_wiring.cc
  DEPS goat_server_core goat_dds)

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
    cmd_study.cc
    cmd_worker.cc
    cmd_render.cc
    cmd_bench_server.cc
    cmd_bench_study.cc
    cmd_bench_dds.cc
    cmd_train.cc
    train_workers.cc
    cmd_train_pop.cc
    cmd_train_coop.cc
    cmd_vae.cc
    cmd_reproduce.cc
    cmd_human.cc
    cmd_plot.cc
    cmd_bench_train.cc
    cmd_bench_startup.cc
    bench_common.cc
    draw.cc
    files.cc
  DEPS goat_game goat_agents goat_server_core goat_server_net goat_server_study goat_server_store goat_study_client goat_cli_dds goat_training goat_training_remote goat_cmg goat_crg CLI11::CLI11 ${CMAKE_DL_LIBS})
target_compile_definitions(goat_cli PRIVATE GOAT_TOOLS_DIR="${PROJECT_SOURCE_DIR}/tools"
                                             GOAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(goat_cli PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

# libgoat_draw.so beside the binary: everything that needs OpenCV (render, plot, heat maps),
# dlopen'ed by cli/draw.cc the first time a command draws, so other commands start without it.
add_library(goat_draw MODULE draw_plugin.cc)
target_link_libraries(goat_draw PRIVATE goat_server_render goat_plot)
goat_target_settings(goat_draw)
target_link_options(goat_draw PRIVATE -Wl,--exclude-libs,ALL)
set_target_properties(goat_draw PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}
                                           CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
add_dependencies(goat_cli goat_draw)
