# treecage::viewer — the OpenGL side of the engine: a GL 3.3 core context (a window, or a hidden
# one for headless pictures), the tree drawn with its cage deformation done in the vertex shader,
# the interactive viewer with its Dear ImGui panel, and videos through the ffmpeg program.
# GL stays out of deform/, sim/ and treecage::engine. Built in the build tree only (not part of
# the installed package: it would make every consumer find GLFW, libepoxy and ImGui).
find_package(glfw3 3.3 REQUIRED)
pkg_check_modules(epoxy REQUIRED IMPORTED_TARGET epoxy)  # GL loader: no init call, any context
pkg_check_modules(imgui REQUIRED IMPORTED_TARGET imgui)  # Debian's libimgui.a has the backends
file(GLOB viewer_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(treecage_viewer STATIC ${viewer_sources})
add_library(treecage::viewer ALIAS treecage_viewer)
set_target_properties(treecage_viewer PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(treecage_viewer PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(treecage_viewer PUBLIC cxx_std_20)
target_link_libraries(treecage_viewer PUBLIC treecage::engine
                      PRIVATE glfw PkgConfig::epoxy PkgConfig::imgui treecage::compile_options)
