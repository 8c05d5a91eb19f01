# Runs check_gltf.mjs (the Khronos glTF-Validator and three.js) over the cases that
# gltf_check_cases wrote. Fails loudly without Node.js.
#   cmake -DSOURCE=<tests/gltf_check> -DDESTINATION=<build>/tests/gltf_check -P run_check.cmake
find_program(NODE node)
if(NOT NODE)
    message(FATAL_ERROR "node was not found: the glTF checks need Node.js 18+ "
                        "(Debian: apt-get install nodejs npm)")
endif()
execute_process(COMMAND ${NODE} ${SOURCE}/check_gltf.mjs --modules ${DESTINATION}/node_modules
                        ${DESTINATION}/cases/manifest.json
                RESULT_VARIABLE result)
if(NOT result EQUAL 0)
    message(FATAL_ERROR "check_gltf.mjs failed (${result})")
endif()
