# The animated glTF exports checked by real clients (docs/gltf-export.md): gltf_check_cases
# writes every preset × clip kind × encoding, then check_gltf.mjs runs the Khronos
# glTF-Validator and three.js (GLTFLoader + AnimationMixer in Node) over them. The npm packages
# come from package-lock.json, installed once into this build folder (offline afterwards).
# Run: ctest -L gltf_check
add_executable(gltf_check_cases gltf_check_cases.cpp)
target_link_libraries(gltf_check_cases PRIVATE treecage::engine nlohmann_json::nlohmann_json
                                               treecage::compile_options)

set(gltf_check_arguments -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}
                         -DDESTINATION=${CMAKE_CURRENT_BINARY_DIR})
add_test(NAME gltf_check_npm_install
         COMMAND ${CMAKE_COMMAND} ${gltf_check_arguments}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/npm_install.cmake)
set_tests_properties(gltf_check_npm_install PROPERTIES
    FIXTURES_SETUP gltf_check_npm LABELS gltf_check TIMEOUT 600)
add_test(NAME gltf_check_write_cases
         COMMAND gltf_check_cases ${CMAKE_CURRENT_BINARY_DIR}/cases)
set_tests_properties(gltf_check_write_cases PROPERTIES
    FIXTURES_SETUP gltf_check_cases LABELS gltf_check)
add_test(NAME gltf_check_clients
         COMMAND ${CMAKE_COMMAND} ${gltf_check_arguments}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/run_check.cmake)
set_tests_properties(gltf_check_clients PROPERTIES
    FIXTURES_REQUIRED "gltf_check_npm;gltf_check_cases" LABELS gltf_check TIMEOUT 300)
