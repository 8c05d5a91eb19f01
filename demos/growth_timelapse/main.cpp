// growth_timelapse: a video of the default tree growing from a seedling, with a breeze over it,
// rendered offscreen (a hidden GL context; run under xvfb-run without a desktop).

#include <cstdio>
#include <cstdlib>
#include <string>

#include <CLI/CLI.hpp>

#include "treecage/engine/generator.hpp"
#include "treecage/viewer/gl_context.hpp"
#include "treecage/viewer/headless.hpp"

int main(int argc, char** argv) {
    CLI::App app{"growth_timelapse: seedling to tree, with wind, as a video"};
    treecage::HeadlessRenderSettings settings;
    settings.video_path = "growth_timelapse.mp4";
    bool headless = true;
    float detail = 1.0f;
    app.add_option("--video", settings.video_path, "Output video: .mp4 or .gif")
        ->capture_default_str();
    app.add_option("--frames", settings.max_frames, "At most this many frames");
    app.add_flag("--headless", headless, "Accepted for symmetry: this demo is always offscreen");
    app.add_option("--width", settings.width, "Video width")->capture_default_str();
    app.add_option("--height", settings.height, "Video height")->capture_default_str();
    app.add_option("--detail", detail, "Mesh detail of the tree")->capture_default_str();
    CLI11_PARSE(app, argc, argv);

    const char* required = std::getenv("TREECAGE_REQUIRE_DISPLAY");
    if (!treecage::display_available() && (required == nullptr || *required == '\0')) {
        std::fprintf(stderr, "growth_timelapse: skipped: no display (run under xvfb-run -a)\n");
        return 77;  // ctest SKIP_RETURN_CODE
    }
    settings.timeline.kind = treecage::ClipKind::growth;
    settings.timeline.wind = treecage::WindSettings::breeze();
    settings.timeline.growth.growth_seconds = 12.0f;
    settings.settle_seconds = 3.0;
    settings.duration_seconds = 0.0;  // growth + settle
    settings.pitch_degrees = 10.0f;

    treecage::Result<treecage::TreeParameters> preset =
        treecage::preset_parameters(treecage::default_preset_name());
    treecage::GenerateOptions generate;
    generate.detail = detail;
    treecage::Result<treecage::TreeModel> model =
        preset ? treecage::generate_tree(*preset, generate)
               : treecage::Result<treecage::TreeModel>(preset.error());
    if (!model) {
        std::fprintf(stderr, "growth_timelapse: error: %s\n", model.error().message.c_str());
        return 1;
    }
    treecage::Result<treecage::HeadlessRenderReport> report =
        treecage::render_headless(*model, settings);
    if (!report) {
        std::fprintf(stderr, "growth_timelapse: error: %s\n", report.error().message.c_str());
        return 1;
    }
    std::printf("growth_timelapse: %s, %lld frames, %.1f frames/s (%s)\n",
                settings.video_path.c_str(), static_cast<long long>(report->frames),
                report->frames_per_second, report->gl.c_str());
    return 0;
}
