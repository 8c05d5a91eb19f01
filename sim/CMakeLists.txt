# treecage::sim — wind field, growth schedule and the spring system over cage vertices. Pure math
# on spans: no I/O, no GL. Uses only the public API of treecage::deform.
file(GLOB sim_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
treecage_module(NAME sim
    SOURCES ${sim_sources}
    PUBLIC_DEPS treecage::deform treecage::model
    PRIVATE_DEPS OpenMP::OpenMP_CXX)
