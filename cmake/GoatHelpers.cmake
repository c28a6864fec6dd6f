# Shared compile settings for the project's own targets.
include(GoogleTest)

set(GOAT_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast
    -Wcast-align -Woverloaded-virtual -Wnull-dereference -Werror
    # GCC 12 at -O3 reports std::string concatenations as overlapping memcpy (GCC bug 105651).
    -Wno-restrict)

set(GOAT_SANITIZE_FLAGS "")
if(GOAT_SANITIZE)
  string(REPLACE "," ";" _goat_san_list "${GOAT_SANITIZE}")
  foreach(_san IN LISTS _goat_san_list)
    if(NOT _san MATCHES "^(address|undefined|thread|leak)$")
      message(FATAL_ERROR "GOAT_SANITIZE: unknown sanitizer '${_san}' (use address, undefined, thread, leak)")
    endif()
  endforeach()
  set(GOAT_SANITIZE_FLAGS -fsanitize=${GOAT_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all -O1)
endif()

function(goat_target_settings target)
  target_compile_options(${target} PRIVATE ${GOAT_WARNINGS})
  # φ must be reproduced bit for bit: never let the compiler reassociate floating point.
  target_compile_options(${target} PRIVATE -fno-fast-math -ffp-contract=off)
  # Position-independent code without the cost of symbol interposition (calls stay direct).
  target_compile_options(${target} PRIVATE -fno-semantic-interposition)
  if(CMAKE_BUILD_TYPE STREQUAL "Release")
    target_compile_options(${target} PRIVATE -O3)
  endif()
  if(GOAT_NATIVE)
    # GCC 12 reports false maybe-uninitialized warnings inside its own AVX-512 headers.
    target_compile_options(${target} PRIVATE -march=native -Wno-maybe-uninitialized -Wno-uninitialized)
  endif()
  if(GOAT_SANITIZE_FLAGS)
    target_compile_options(${target} PRIVATE ${GOAT_SANITIZE_FLAGS})
    target_link_options(${target} PRIVATE ${GOAT_SANITIZE_FLAGS})
  endif()
endfunction()

# goat_add_library(NAME SOURCES ... [DEPS ...])
function(goat_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  if(ARG_SOURCES)
    add_library(${name} STATIC ${ARG_SOURCES})
    target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
    goat_target_settings(${name})
    if(GOAT_SANITIZE_FLAGS)
      target_link_options(${name} INTERFACE ${GOAT_SANITIZE_FLAGS})
    endif()
  else()
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} INTERFACE ${ARG_DEPS})
  endif()
endfunction()

# goat_add_executable(NAME SOURCES ... [DEPS ...])
function(goat_add_executable name)
  cmake_parse_arguments(ARG "" "OUTPUT_NAME" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  goat_target_settings(${name})
  if(ARG_OUTPUT_NAME)
    set_target_properties(${name} PROPERTIES OUTPUT_NAME ${ARG_OUTPUT_NAME})
  endif()
endfunction()

# goat_add_test(NAME SOURCES ... [DEPS ...] [LABELS ...] [TIMEOUT s])
function(goat_add_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT;RESOURCE_LOCK" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE GOAT_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
                                             GOAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  goat_target_settings(${name})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  # One ctest entry per test case, so a failure names its case and ctest can run them in parallel.
  # PROPERTIES is a flat key/value list that gtest_discover_tests splits at every semicolon: two
  # labels ("unit;net") would pair up wrongly ("LABELS unit net RESOURCE_LOCK dds") and the lock
  # was lost that way, so DDS tests could meet on one domain. The labels become one ("unit,net";
  # ctest -L takes a regular expression, so -L net still selects them).
  string(REPLACE ";" "," labels "${ARG_LABELS}")
  if(ARG_RESOURCE_LOCK)
    gtest_discover_tests(${name} PROPERTIES TIMEOUT ${ARG_TIMEOUT} RESOURCE_LOCK ${ARG_RESOURCE_LOCK}
                         LABELS "${labels}" DISCOVERY_TIMEOUT 60)
  else()
    gtest_discover_tests(${name} PROPERTIES TIMEOUT ${ARG_TIMEOUT} LABELS "${labels}"
                         DISCOVERY_TIMEOUT 60)
  endif()
endfunction()
