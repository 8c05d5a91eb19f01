add_executable(export_gltf main.cpp)
target_link_libraries(export_gltf PRIVATE treecage::engine CLI11::CLI11 treecage::compile_options)
if(TREECAGE_BUILD_TESTS)
    add_test(NAME demo_export_gltf_smoke
             COMMAND export_gltf --seconds 1 --fps 10 --detail 0.3
                     --out ${CMAKE_CURRENT_BINARY_DIR}/export_gltf_smoke.glb)
    set_tests_properties(demo_export_gltf_smoke PROPERTIES LABELS demos
                         PASS_REGULAR_EXPRESSION "wrote .*export_gltf_smoke.glb")
endif()
