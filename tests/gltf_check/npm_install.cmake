# Installs the glTF checkers (gltf-validator, three) with `npm ci` from this folder's
# package-lock.json into DESTINATION (the build folder), once: later runs find the lock file
# they were installed from and need no network. Fails loudly without npm.
#   cmake -DSOURCE=<tests/gltf_check> -DDESTINATION=<build>/tests/gltf_check -P npm_install.cmake
foreach(variable SOURCE DESTINATION)
    if(NOT DEFINED ${variable})
        message(FATAL_ERROR "npm_install.cmake: pass -D${variable}=...")
    endif()
endforeach()

set(stamp ${DESTINATION}/node_modules/.treecage-package-lock.json)
if(EXISTS ${stamp} AND EXISTS ${DESTINATION}/node_modules/gltf-validator/package.json
   AND EXISTS ${DESTINATION}/node_modules/three/package.json)
    file(SHA256 ${stamp} installed)
    file(SHA256 ${SOURCE}/package-lock.json wanted)
    if(installed STREQUAL wanted)
        message(STATUS "glTF checkers already installed in ${DESTINATION}/node_modules")
        return()
    endif()
endif()

find_program(NPM npm)
if(NOT NPM)
    message(FATAL_ERROR
        "npm was not found: the glTF checks need Node.js 18+ and npm (Debian: apt-get install "
        "nodejs npm) to install gltf-validator and three from tests/gltf_check/package-lock.json")
endif()
file(MAKE_DIRECTORY ${DESTINATION})
file(COPY ${SOURCE}/package.json ${SOURCE}/package-lock.json DESTINATION ${DESTINATION})
message(STATUS "npm ci in ${DESTINATION}")
execute_process(COMMAND ${NPM} ci --no-audit --no-fund --prefer-offline
                WORKING_DIRECTORY ${DESTINATION} RESULT_VARIABLE result)
if(NOT result EQUAL 0)
    message(FATAL_ERROR "npm ci failed (${result}) in ${DESTINATION}: the glTF checkers are not "
                        "installed (is the npm registry reachable, or the npm cache filled?)")
endif()
file(COPY_FILE ${SOURCE}/package-lock.json ${stamp})
