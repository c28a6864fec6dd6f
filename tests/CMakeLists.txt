# Tests: unit/ (engine pieces, small games), parity/ (reference traces).
goat_add_test(game_unit_tests
  SOURCES
    unit/literal_test.cc
    unit/layout_test.cc
    unit/engine_test.cc
    unit/conformance_test.cc
    unit/malformed_test.cc
    unit/env_test.cc
    unit/small_games_test.cc
    support/data.cc
    support/compare.cc
  DEPS goat_game nlohmann_json::nlohmann_json ZLIB::ZLIB
  LABELS unit)
goat_add_test(agents_unit_tests
  SOURCES
    unit/nn_test.cc
    unit/agents_test.cc
    unit/policy_test.cc
    unit/golden_test.cc
    unit/checkpoint_test.cc
    support/data.cc
  DEPS goat_agents nlohmann_json::nlohmann_json ZLIB::ZLIB
  LABELS unit)
goat_add_test(parity_tests
  SOURCES
    parity/trajectory_test.cc
    parity/scenario_test.cc
    parity/human_data_test.cc
    support/data.cc
    support/compare.cc
  DEPS goat_game nlohmann_json::nlohmann_json ZLIB::ZLIB
  LABELS parity)

add_test(NAME cli_simulate_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/simulate_cli_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_simulate_contract PROPERTIES TIMEOUT 300 LABELS "unit;cli")

# Browser end-to-end: goat serve + Debian chromium driven by playwright-core (tests/e2e).
add_test(NAME e2e_browser_play
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/run_e2e.sh $<TARGET_FILE:goat_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/e2e)
set_tests_properties(e2e_browser_play PROPERTIES TIMEOUT 240 LABELS "e2e" RUN_SERIAL TRUE)

goat_add_test(server_core_tests
  SOURCES server/core_test.cc server/plan_test.cc
  DEPS goat_server_core nlohmann_json::nlohmann_json
  LABELS unit)
goat_add_test(server_net_tests
  SOURCES server/net_test.cc server/hardening_test.cc
  DEPS goat_server_net nlohmann_json::nlohmann_json
  LABELS "unit;net")
target_compile_options(server_net_tests PRIVATE -Wno-null-dereference)
goat_add_test(server_render_tests
  SOURCES server/render_test.cc
  DEPS goat_server_render goat_plot
  LABELS unit)
add_test(NAME cli_startup_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/startup_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_startup_contract PROPERTIES TIMEOUT 120 LABELS "unit;cli")
add_test(NAME cli_serve_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/serve_cli_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_serve_contract PROPERTIES TIMEOUT 300 LABELS "unit;cli;net")
add_test(NAME cli_serve_crash_safety
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/serve_crash_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_serve_crash_safety PROPERTIES TIMEOUT 300 LABELS "unit;cli;net")

goat_add_test(training_unit_tests
  SOURCES training/ppo_test.cc training/self_play_test.cc training/digest_test.cc training/platform_test.cc training/human_data_test.cc training/population_test.cc training/comedi_test.cc training/vae_test.cc training/latent_test.cc training/shards_test.cc training/stages_test.cc
          support/data.cc
  DEPS goat_training nlohmann_json::nlohmann_json ZLIB::ZLIB
  LABELS unit)
goat_add_test(small_games_unit_tests
  SOURCES training/cmg_methods_test.cc training/crg_methods_test.cc
  DEPS goat_cmg goat_crg
  LABELS unit)
if(GOAT_SANITIZE)
  set(GOAT_BUILD_FLAVOUR sanitize)
elseif(CMAKE_BUILD_TYPE STREQUAL "Release")
  set(GOAT_BUILD_FLAVOUR release)
else()
  set(GOAT_BUILD_FLAVOUR ${CMAKE_BUILD_TYPE})
endif()
target_compile_definitions(training_unit_tests PRIVATE GOAT_BUILD_FLAVOUR="${GOAT_BUILD_FLAVOUR}")
add_test(NAME cli_train_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/train_cli_test.sh $<TARGET_FILE:goat_cli>
                 ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_train_contract PROPERTIES TIMEOUT 300 LABELS "unit;cli")
# The whole smoke pipeline takes minutes in a release build; under the sanitizers it would take
# most of an hour, so that half runs its stages' own tests (cli_pop_contract) instead.
if(NOT GOAT_SANITIZE)
  add_test(NAME cli_reproduce_contract
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/reproduce_cli_test.sh $<TARGET_FILE:goat_cli>)
  set_tests_properties(cli_reproduce_contract PROPERTIES TIMEOUT 1200 LABELS "unit;cli")
endif()
add_test(NAME cli_cmg_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cmg_cli_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_cmg_contract PROPERTIES TIMEOUT 600 LABELS "unit;cli")
add_test(NAME cli_crg_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/crg_cli_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_crg_contract PROPERTIES TIMEOUT 600 LABELS "unit;cli")
add_test(NAME cli_pop_contract
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/pop_cli_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_pop_contract PROPERTIES TIMEOUT 300 LABELS "unit;cli")

# Learning checks: hours on 2 cores, run only with GOAT_LONG_TESTS=1 (skipped otherwise).
add_test(NAME long_learning_checks
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/long/learning_test.sh $<TARGET_FILE:goat_cli>
                 ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(long_learning_checks PROPERTIES TIMEOUT 14400 SKIP_RETURN_CODE 77 LABELS long)
goat_add_test(study_tests
  SOURCES study/assignment_test.cc study/store_test.cc study/analysis_test.cc
  DEPS goat_server_study goat_server_store nlohmann_json::nlohmann_json
  LABELS unit)
goat_add_test(study_flow_tests
  SOURCES study/flow_test.cc
  DEPS goat_study_client goat_server_net goat_training nlohmann_json::nlohmann_json
  LABELS "unit;net")
target_compile_options(study_flow_tests PRIVATE -Wno-null-dereference)
# A study in the browser: three participants complete it; the export holds all their steps.
add_test(NAME e2e_browser_study
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/run_e2e_study.sh $<TARGET_FILE:goat_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/e2e_study)
set_tests_properties(e2e_browser_study PROPERTIES TIMEOUT 300 LABELS "e2e" RUN_SERIAL TRUE)
# DDS tests take their domain ids from their process ids; the lock keeps two of them from ever
# running at once (and so from meeting on one domain).
goat_add_test(dds_tests
  SOURCES dds/dds_test.cc dds/dds_rollout_test.cc
  DEPS goat_cli_dds goat_dds goat_server_core goat_training goat_training_remote
  LABELS "unit;net"
  RESOURCE_LOCK dds)
target_link_libraries(dds_tests PRIVATE goat_dds_gen)
add_test(NAME cli_dds_remote_agent
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/dds_cli_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_dds_remote_agent PROPERTIES TIMEOUT 120 LABELS "unit;cli;net" RESOURCE_LOCK dds)
add_test(NAME cli_dds_train
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/dds_train_test.sh $<TARGET_FILE:goat_cli>)
set_tests_properties(cli_dds_train PROPERTIES TIMEOUT 600 LABELS "unit;cli;net" RESOURCE_LOCK dds)
