# The programs users run. Thin: parse, call, report.
# The treecage subcommands (every treecage/*.cpp but main.cpp) form a static library, so that
# the CLI fuzz harness (tests/fuzz/) parses command lines exactly as the program does.
file(GLOB treecage_cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/treecage/*.cpp)
list(REMOVE_ITEM treecage_cli_sources ${CMAKE_CURRENT_SOURCE_DIR}/treecage/main.cpp)
add_library(treecage_cli STATIC ${treecage_cli_sources})
target_include_directories(treecage_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/treecage)
target_link_libraries(treecage_cli PUBLIC treecage::engine CLI11::CLI11
                                   PRIVATE treecage::compile_options)

add_executable(treecage treecage/main.cpp)
target_link_libraries(treecage PRIVATE treecage_cli treecage::compile_options)
install(TARGETS treecage RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
target_link_libraries(treecage_cli PUBLIC treecage::viewer)  # the render and view commands
if(TREECAGE_BUILD_TESTS)
    enable_testing()  # the demos' smoke tests (below) are registered before tests/ enables it
endif()
add_subdirectory(wind_playback)
add_subdirectory(growth_timelapse)
add_subdirectory(export_gltf)
