// wind_playback: the viewer playing a wind clip of the default tree. Interactive by default;
// `--headless --frames N` runs N frames in a hidden window (the ctest smoke test, under Xvfb).

#include <cstdio>
#include <cstdlib>
#include <string>

#include <CLI/CLI.hpp>

#include "treecage/viewer/gl_context.hpp"
#include "treecage/viewer/viewer_app.hpp"

int main(int argc, char** argv) {
    CLI::App app{"wind_playback: the default tree in a breeze, in the viewer"};
    treecage::ViewerOptions options;
    std::string wind = "strong";
    app.add_option("--frames", options.max_frames, "Quit after this many frames");
    app.add_flag("--headless", options.hidden, "A hidden window and fixed 1/30 s steps");
    app.add_option("--wind", wind, "breeze, strong or storm")
        ->check(CLI::IsMember({"breeze", "strong", "storm"}))
        ->capture_default_str();
    CLI11_PARSE(app, argc, argv);
    options.timeline.wind = wind == "breeze"  ? treecage::WindSettings::breeze()
                            : wind == "storm" ? treecage::WindSettings::storm()
                                              : treecage::WindSettings::strong();
    if (options.hidden) options.fixed_frame_seconds = 1.0 / 30.0;
    options.show_cages = true;

    const char* required = std::getenv("TREECAGE_REQUIRE_DISPLAY");
    if (options.hidden && !treecage::display_available() &&
        (required == nullptr || *required == '\0')) {
        std::fprintf(stderr, "wind_playback: skipped: no display (run under xvfb-run -a)\n");
        return 77;  // ctest SKIP_RETURN_CODE
    }
    treecage::Result<treecage::ViewerReport> report = treecage::run_viewer(options);
    if (!report) {
        std::fprintf(stderr, "wind_playback: error: %s\n", report.error().message.c_str());
        return 1;
    }
    std::printf("wind_playback: %lld frames, %.1f frames/s, clip time %.2f s (%s)\n",
                static_cast<long long>(report->frames), report->frames_per_second,
                report->simulated_seconds, report->gl.c_str());
    return report->frames > 0 ? 0 : 1;
}
