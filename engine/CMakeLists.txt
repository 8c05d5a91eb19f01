# treecage::engine — everything around the core: procedural generator, import/export,
# the animation timeline, collision diagnostics, rendering.
find_package(embree 3 REQUIRED)  # collision diagnostics (collisions.cpp), private to the engine
file(GLOB engine_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
treecage_module(NAME engine
    SOURCES ${engine_sources}
    PUBLIC_DEPS treecage::model treecage::deform treecage::sim
    PRIVATE_DEPS TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX
                 PkgConfig::stb Eigen3::Eigen embree)
add_subdirectory(viewer)  # treecage::viewer: the OpenGL viewer and headless rendering
