# goat_game: the environments (standard library only).
file(GLOB GOAT_LAYOUT_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/layouts/*.layout)
set(GOAT_EMBEDDED_LAYOUTS ${CMAKE_CURRENT_BINARY_DIR}/layouts_embedded.cc)
add_custom_command(
  OUTPUT ${GOAT_EMBEDDED_LAYOUTS}
  COMMAND ${CMAKE_COMMAND} -DLAYOUT_DIR=${CMAKE_CURRENT_SOURCE_DIR}/layouts
          -DOUTPUT=${GOAT_EMBEDDED_LAYOUTS} -P ${PROJECT_SOURCE_DIR}/cmake/EmbedLayouts.cmake
  DEPENDS ${GOAT_LAYOUT_FILES} ${PROJECT_SOURCE_DIR}/cmake/EmbedLayouts.cmake
  COMMENT "Embedding bundled layouts")

goat_add_library(goat_game
  SOURCES
    literal.cc
    layout.cc
    bundled.cc
    engine.cc
    motion.cc
    encodings.cc
    state_json.cc
    env.cc
    files.cc
    action_json.cc
    thread_pool.cc
    cmg.cc
    crg.cc
    ${GOAT_EMBEDDED_LAYOUTS}
  DEPS Threads::Threads)
