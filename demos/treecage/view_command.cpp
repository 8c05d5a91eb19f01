// treecage view: the interactive viewer (a window; without a display it says to use
// `treecage render`). Controls: docs/viewer.md.

#include <cstdio>
#include <memory>

#include "cli.hpp"
#include "clip_output.hpp"
#include "treecage/viewer/viewer_app.hpp"

namespace treecage::cli {
namespace {

struct ViewArguments {
    std::string source;
    std::uint32_t seed = 1;
    float detail = 1.0f;
    WindArguments wind;
    std::string clip = "wind";
    float w = 0.2f;
    int depth = 3;
    int segments = 1;
    std::string edits;
    int width = 1280;
    int height = 800;
    std::int64_t frames = -1;
    bool headless = false;
    bool cages = false;
    bool contacts = false;
    bool paused = false;
    bool flat = false;
    std::string state_out;
    std::string ready_file;
    std::string save_edits;
};

int run_view(const CLI::App& command, const ViewArguments& arguments) {
    Result<WindSettings> wind = arguments.wind.settings();
    if (!wind) return report_error(command, wind.error().message);
    ViewerOptions options;
    options.source = arguments.source.empty() ? "apple" : arguments.source;
    options.seed = arguments.seed;
    options.detail = arguments.detail;
    options.timeline.kind = arguments.clip == "grow" ? ClipKind::growth : ClipKind::wind;
    options.timeline.wind = *wind;
    options.timeline.global_weight = arguments.w;
    options.timeline.rig.depth = arguments.depth;
    options.timeline.rig.segments = arguments.segments;
    options.edits_path = arguments.edits;
    options.width = arguments.width;
    options.height = arguments.height;
    options.max_frames = arguments.frames;
    options.hidden = arguments.headless;
    options.show_cages = arguments.cages;
    options.show_contacts = arguments.contacts;
    options.play = !arguments.paused;
    options.flat_shading = arguments.flat;
    options.state_path = arguments.state_out;
    options.ready_path = arguments.ready_file;
    options.save_edits_path = arguments.save_edits;
    if (arguments.headless) options.fixed_frame_seconds = 1.0 / 30.0;
    Result<ViewerReport> report = run_viewer(options);
    if (!report) return report_error(command, report.error().message);
    std::printf("viewer:    %lld frames in %.1f s (%.1f frames/s), clip time %.2f s, %s\n",
                static_cast<long long>(report->frames), report->seconds, report->frames_per_second,
                report->simulated_seconds, report->gl.c_str());
    std::printf("edits:     %zu\n", report->edits);
    if (report->normals_milliseconds > 0.0)
        std::printf("normals:   %.3f ms per frame (CPU deformer + upload, smooth shading)\n",
                    report->normals_milliseconds);
    if (arguments.contacts) std::printf("contacts:  %zu in the last frame\n", report->contacts);
    return 0;
}

}  // namespace

void add_view_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<ViewArguments>();
    CLI::App* command = app.add_subcommand("view", "Open the interactive viewer (needs a display)");
    command->add_option("tree", arguments->source, "File or preset name (default: apple)");
    command->add_option("--tree-seed", arguments->seed, "Random seed of a preset tree")
        ->capture_default_str();
    command->add_option("--detail", arguments->detail, "Mesh detail of a preset tree")
        ->check(finite_in(0.01, 64.0))
        ->capture_default_str();
    arguments->wind.add_options(*command, "breeze");
    command->add_option("--clip", arguments->clip, "Motion: wind, or grow (seedling to tree)")
        ->check(CLI::IsMember({"wind", "grow"}))
        ->capture_default_str();
    command->add_option("--w", arguments->w, "Share of the global cage, equation (1)")
        ->check(finite_in(0.0, 1.0))
        ->capture_default_str();
    command->add_option("--depth", arguments->depth, "Cage levels (3: trunk, limbs, sub-branches)")
        ->check(CLI::Range(1, 16))
        ->capture_default_str();
    command->add_option("--segments", arguments->segments, "Segments of each cage along its axis")
        ->check(CLI::Range(1, 64))
        ->capture_default_str();
    command->add_option("--edit", arguments->edits,
                        "Cage edits to load, JSON (docs/cage-edits.md)");
    command->add_option("--width", arguments->width, "Window width")
        ->check(CLI::Range(64, 16384))
        ->capture_default_str();
    command->add_option("--height", arguments->height, "Window height")
        ->check(CLI::Range(64, 16384))
        ->capture_default_str();
    command->add_option("--frames", arguments->frames, "Quit after this many frames")
        ->check(CLI::Range(std::int64_t{0}, std::int64_t{1} << 40));
    command->add_flag(
        "--headless", arguments->headless,
        "A hidden window, fixed 1/30 s steps (smoke tests; needs a display, e.g. Xvfb)");
    command->add_flag("--cages", arguments->cages, "Show the cages from the start");
    command->add_flag("--contacts", arguments->contacts, "Show collision contacts from the start");
    command->add_flag("--paused", arguments->paused, "Start paused");
    command->add_flag("--flat", arguments->flat, "Flat shading (facets) instead of smooth");
    command->add_option("--state-out", arguments->state_out,
                        "Write the viewer's state (camera, panel widgets, edits) as JSON at exit");
    command->add_option(
        "--ready-file", arguments->ready_file,
        "Write the same state after the 4th frame (for scripts driving the window)");
    command->add_option("--save-edits-on-exit", arguments->save_edits,
                        "Write the cage edits (EDITS.json) at exit");
    commands.push_back({command, [command, arguments] { return run_view(*command, *arguments); }});
}

}  // namespace treecage::cli
