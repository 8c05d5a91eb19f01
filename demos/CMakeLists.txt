# The programs users run. Thin: parse, call, report.
file(GLOB treecage_cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/treecage/*.cpp)
add_executable(treecage ${treecage_cli_sources})
target_link_libraries(treecage PRIVATE treecage::engine CLI11::CLI11 treecage::compile_options)
install(TARGETS treecage RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
