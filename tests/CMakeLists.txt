find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

# Shared fixtures (small hand-built trees, temp dirs) for every test executable.
file(GLOB test_support_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
add_library(treecage_test_support STATIC ${test_support_sources})
target_include_directories(treecage_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_link_libraries(treecage_test_support PUBLIC treecage::engine GTest::gtest
                      PRIVATE treecage::compile_options)

# One executable per tests/<module>/test_*.cpp, its tests registered with ctest.
foreach(module model engine deform sim demos viewer)
    file(GLOB module_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/test_*.cpp)
    foreach(source ${module_tests})
        get_filename_component(name ${source} NAME_WE)
        add_executable(${name} ${source})
        target_link_libraries(${name} PRIVATE treecage_test_support GTest::gtest_main
                                              treecage::compile_options)
        if(module STREQUAL "viewer")
            target_link_libraries(${name} PRIVATE treecage::viewer)
        endif()
        target_compile_definitions(${name} PRIVATE
            TREECAGE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
            TREECAGE_CLI="$<TARGET_FILE:treecage>")
        gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${module})
    endforeach()
endforeach()

add_subdirectory(consumer)
add_subdirectory(gltf_check)  # animated glTF: Khronos validator + three.js (npm fixture)

if(TREECAGE_FUZZ)
    add_subdirectory(fuzz)  # libFuzzer harnesses, clang only (docs/reliability.md)
endif()

if(TREECAGE_BUILD_BENCHMARKS)
    add_subdirectory(bench)
endif()
