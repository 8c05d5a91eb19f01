# Benchmarks: programs, not timed tests. Run them from a Release build; each prints medians and
# ratios measured in one run (see docs/benchmarks.md).
file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(source ${bench_sources})
    get_filename_component(name ${source} NAME_WE)
    add_executable(${name} ${source} benchmark_support.cpp)
    target_link_libraries(${name} PRIVATE treecage::engine OpenMP::OpenMP_CXX
                                          treecage::compile_options)
    # Smoke run at a tiny size so that a benchmark that crashes fails the suite.
    add_test(NAME ${name}_smoke COMMAND ${name} --smoke)
    set_tests_properties(${name}_smoke PROPERTIES LABELS bench)
endforeach()
