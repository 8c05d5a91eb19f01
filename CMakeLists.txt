cmake_minimum_required(VERSION 3.25)
project(treecage VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Cage-based procedural animation of trees: MVC cages, wind and growth")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(TREECAGE_WARNINGS_AS_ERRORS "Treat compiler warnings as errors" OFF)
option(TREECAGE_NATIVE "Tune for the build machine's own ISA (-march=native); off = portable" OFF)
option(TREECAGE_BUILD_TESTS "Build the test suite" ON)
option(TREECAGE_BUILD_BENCHMARKS "Build the benchmark programs" ON)
set(TREECAGE_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GNUInstallDirs)
include(TreecageCompileOptions)

find_package(glm CONFIG REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(TinyGLTF CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(Eigen3 CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(stb REQUIRED IMPORTED_TARGET stb)  # stb_image_write, for PNG output

add_subdirectory(engine/model)
add_subdirectory(deform)
add_subdirectory(sim)
add_subdirectory(engine)
add_subdirectory(demos)

if(TREECAGE_BUILD_TESTS)
    enable_testing()
    add_subdirectory(tests)
endif()

include(TreecageInstall)
