# Warnings, sanitizers and ISA choice shared by every treecage target.
add_library(treecage_compile_options INTERFACE)
add_library(treecage::compile_options ALIAS treecage_compile_options)
target_compile_features(treecage_compile_options INTERFACE cxx_std_20)
target_compile_options(treecage_compile_options INTERFACE
    # No silent FMA contraction: results must be bit-identical across ISAs and builds.
    -ffp-contract=off
    -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion
    $<$<BOOL:${TREECAGE_WARNINGS_AS_ERRORS}>:-Werror>
    $<$<BOOL:${TREECAGE_NATIVE}>:-march=native>)
# Sanitizers (e.g. TREECAGE_SANITIZE=address,undefined): every finding aborts the process
# (-fno-sanitize-recover=all; ASan halts on its first error anyway), so a test that trips one
# fails. Run with ASAN_OPTIONS/UBSAN_OPTIONS as .ci/sanitize.sh sets them.
if(TREECAGE_SANITIZE)
    target_compile_options(treecage_compile_options INTERFACE
        -fsanitize=${TREECAGE_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
    target_link_options(treecage_compile_options INTERFACE -fsanitize=${TREECAGE_SANITIZE})
endif()

# libFuzzer harnesses (tests/fuzz/, clang only): every treecage target gets the coverage
# instrumentation the fuzzer steers by; the harnesses themselves link -fsanitize=fuzzer.
option(TREECAGE_FUZZ "Build the libFuzzer harnesses in tests/fuzz (clang only)" OFF)
if(TREECAGE_FUZZ)
    if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
        message(FATAL_ERROR "TREECAGE_FUZZ needs clang (libFuzzer), not ${CMAKE_CXX_COMPILER_ID}")
    endif()
    target_compile_options(treecage_compile_options INTERFACE -fsanitize=fuzzer-no-link)
endif()

# treecage_module(NAME name SOURCES ... DEPS ...) defines library treecage_<name> with the alias
# treecage::<name>, its public headers under include/, exported for find_package(treecage).
function(treecage_module)
    cmake_parse_arguments(ARG "" "NAME" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
    set(target treecage_${ARG_NAME})
    add_library(${target} ${ARG_SOURCES})
    add_library(treecage::${ARG_NAME} ALIAS ${target})
    set_target_properties(${target} PROPERTIES EXPORT_NAME ${ARG_NAME}
                                               POSITION_INDEPENDENT_CODE ON)
    target_include_directories(${target} PUBLIC
        $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
        $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
    target_compile_features(${target} PUBLIC cxx_std_20)
    target_link_libraries(${target} PUBLIC ${ARG_PUBLIC_DEPS}
                                    PRIVATE ${ARG_PRIVATE_DEPS}
                                            $<BUILD_INTERFACE:treecage::compile_options>)
    install(TARGETS ${target} EXPORT treecageTargets
            ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
            LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
    install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endfunction()
