# Installs treecage into a scratch prefix, then configures, builds and runs an outside project
# that finds it with find_package(treecage) and links treecage::deform alone.
add_test(NAME consumer_find_package
    COMMAND ${CMAKE_COMMAND}
        -DBUILD_DIR=${CMAKE_BINARY_DIR}
        -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/project
        -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/work
        -DCONFIG=$<CONFIG>
        -P ${CMAKE_CURRENT_SOURCE_DIR}/run_consumer.cmake)
set_tests_properties(consumer_find_package PROPERTIES LABELS consumer TIMEOUT 600)
