add_executable(wind_playback main.cpp)
target_link_libraries(wind_playback PRIVATE treecage::viewer CLI11::CLI11 treecage::compile_options)
if(TREECAGE_BUILD_TESTS)
    # Needs a display (CI: Xvfb); exits 77 = skipped without one unless TREECAGE_REQUIRE_DISPLAY.
    add_test(NAME demo_wind_playback_smoke COMMAND wind_playback --headless --frames 30)
    set_tests_properties(demo_wind_playback_smoke PROPERTIES SKIP_RETURN_CODE 77 LABELS "demos;opengl")
endif()
