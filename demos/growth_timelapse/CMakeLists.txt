add_executable(growth_timelapse main.cpp)
target_link_libraries(growth_timelapse PRIVATE treecage::viewer CLI11::CLI11
                                               treecage::compile_options)
if(TREECAGE_BUILD_TESTS)
    # Needs a display (CI: Xvfb) and ffmpeg; exits 77 = skipped without a display unless
    # TREECAGE_REQUIRE_DISPLAY is set.
    add_test(NAME demo_growth_timelapse_smoke
             COMMAND growth_timelapse --headless --frames 12 --width 320 --height 240
                     --detail 0.5 --video ${CMAKE_CURRENT_BINARY_DIR}/growth_timelapse_smoke.mp4)
    set_tests_properties(demo_growth_timelapse_smoke PROPERTIES SKIP_RETURN_CODE 77 LABELS "demos;opengl")
endif()
