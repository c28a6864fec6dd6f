cmake_minimum_required(VERSION 3.25)
project(goat_overcooked VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# The component libraries are also linked into the drawing plug-in (a shared module).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(GOAT_NATIVE "Compile with -march=native (binaries then only run on this CPU kind)" OFF)
set(GOAT_SANITIZE "" CACHE STRING "Comma-separated sanitizers, e.g. address,undefined")
option(GOAT_BUILD_TESTS "Build the test suite" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GoatHelpers)

find_package(Threads REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(ZLIB REQUIRED)
if(GOAT_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
endif()

# Components, in dependency order (see docs/DESIGN.md).
add_subdirectory(game)
add_subdirectory(agents)
add_subdirectory(plot)
add_subdirectory(training)
add_subdirectory(server)
add_subdirectory(cli)
if(GOAT_BUILD_TESTS)
  add_subdirectory(tests)
endif()
