# libFuzzer harnesses, one per input parser (TREECAGE_FUZZ=ON, clang). Run them with
# .ci/fuzz.sh (bounded, CI) or .ci/fuzz-long.sh; seeds are in corpus/<harness>/, inputs that
# once crashed in regressions/ (replayed by the fuzz_regressions test). See docs/reliability.md.
set(harnesses gltf_import obj_import skeleton_file cage_edits cli)

# The CLI harness registers the subcommands the program has; wind and grow when cli.hpp
# declares them.
file(READ ${PROJECT_SOURCE_DIR}/demos/treecage/cli.hpp cli_header)
string(FIND "${cli_header}" "add_grow_command" has_grow)
string(FIND "${cli_header}" "add_wind_command" has_wind)

foreach(harness ${harnesses})
    set(target fuzz_${harness})
    add_executable(${target} ${target}.cpp)
    target_link_libraries(${target} PRIVATE treecage::engine treecage::compile_options)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer)
    # Every input that ever crashed a harness, replayed once (libFuzzer runs files given to it).
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${harness})
        add_test(NAME ${target}_regressions
                 COMMAND ${target} -runs=1 ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${harness})
        set_tests_properties(${target}_regressions PROPERTIES LABELS fuzz)
    endif()
    add_test(NAME ${target}_corpus
             COMMAND ${target} -runs=1 ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${harness})
    set_tests_properties(${target}_corpus PROPERTIES LABELS fuzz)
endforeach()
target_link_libraries(fuzz_cli PRIVATE treecage_cli)
if(has_grow GREATER -1 AND has_wind GREATER -1)
    target_compile_definitions(fuzz_cli PRIVATE TREECAGE_FUZZ_HAS_WIND_GROW)
endif()

list(TRANSFORM harnesses PREPEND fuzz_ OUTPUT_VARIABLE harness_targets)
add_custom_target(fuzz_harnesses DEPENDS ${harness_targets})
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
             ${PROJECT_SOURCE_DIR}/demos/treecage/cli.hpp)
