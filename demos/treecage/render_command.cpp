// treecage render: a picture or a video of a tree from an offscreen GL context (no window; run
// it under xvfb-run where there is no desktop). Wind frames are deformed on the GPU.

#include <cstdio>
#include <iostream>
#include <memory>

#include "cli.hpp"
#include "clip_output.hpp"
#include "treecage/viewer/headless.hpp"

namespace treecage::cli {
namespace {

struct RenderArguments {
    TreeArguments tree;
    WindArguments wind;
    std::string clip = "wind";
    double time = 0.0;
    double duration = -1.0;
    double warmup = 3.0;
    double fps = 30.0;
    std::int64_t frames = -1;
    float growth_seconds = 10.0f;
    double settle = 2.0;
    float w = 0.2f;
    std::uint64_t wind_seed = 1;
    int width = 1280;
    int height = 720;
    float yaw = 25.0f;
    float pitch = 8.0f;
    bool cages = false;
    bool skeleton_lines = false;
    bool flat = false;
    bool quiet = false;
    std::string out;
    std::string video;
};

int run_render(const CLI::App& command, const RenderArguments& arguments) {
    Result<WindSettings> wind = arguments.wind.settings();
    if (!wind) return report_error(command, wind.error().message);
    Result<LoadedTree> loaded = load_tree_argument(arguments.tree);
    if (!loaded) return report_error(command, loaded.error().message);

    HeadlessRenderSettings settings;
    const bool growth = arguments.clip == "grow";
    settings.timeline.kind = growth ? ClipKind::growth : ClipKind::wind;
    settings.timeline.wind = *wind;
    settings.timeline.global_weight = arguments.w;
    settings.timeline.seed = arguments.wind_seed;
    settings.timeline.growth.growth_seconds = arguments.growth_seconds;
    settings.warmup_seconds = arguments.warmup;
    settings.duration_seconds =
        arguments.duration > 0.0 ? arguments.duration : (growth ? 0.0 : 5.0);
    settings.settle_seconds = arguments.settle;
    settings.fps = arguments.fps;
    settings.max_frames = arguments.frames;
    settings.width = arguments.width;
    settings.height = arguments.height;
    settings.yaw_degrees = arguments.yaw;
    settings.pitch_degrees = arguments.pitch;
    settings.leaves = arguments.tree.leaves;
    settings.cages = arguments.cages;
    settings.skeleton = arguments.skeleton_lines;
    settings.smooth_shading = !arguments.flat;
    settings.picture_path = arguments.out;
    settings.picture_time = arguments.time;
    settings.video_path = arguments.video;

    const bool show_progress = !arguments.quiet && !arguments.video.empty();
    const RenderProgress progress = [show_progress](std::int64_t done, std::int64_t total) {
        if (show_progress && (done == total || done % 30 == 0))
            std::fprintf(stderr, "\rframes %lld/%lld", static_cast<long long>(done),
                         static_cast<long long>(total));
        if (show_progress && done == total) std::fprintf(stderr, "\n");
    };
    Result<HeadlessRenderReport> report = render_headless(loaded->tree.model, settings, progress);
    if (!report) return report_error(command, report.error().message);
    std::cout << "tree:      " << loaded->description << "\n";
    std::cout << "gl:        " << report->gl << "\n";
    if (!arguments.out.empty()) std::cout << "picture:   " << arguments.out << "\n";
    if (!arguments.video.empty())
        std::printf("video:     %s (%lld frames, %.1f frames/s rendered)\n",
                    arguments.video.c_str(), static_cast<long long>(report->frames),
                    report->frames_per_second);
    return 0;
}

}  // namespace

void add_render_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<RenderArguments>();
    CLI::App* command = app.add_subcommand(
        "render", "Render a picture or a video of a tree offscreen with OpenGL (no window)");
    command->add_option("tree", arguments->tree.source, "File or preset name (default: apple)");
    command->add_option("--preset", arguments->tree.source, "Preset name (same as TREE)");
    arguments->tree.add_generator_options(*command);
    command->add_option("--clip", arguments->clip, "Motion: wind, or grow (seedling to tree)")
        ->check(CLI::IsMember({"wind", "grow"}))
        ->capture_default_str();
    command->add_option("--time", arguments->time, "Simulation time of the picture [s]")
        ->check(finite_in(0.0, 86400.0))
        ->capture_default_str();
    command
        ->add_option("--duration", arguments->duration,
                     "Video length [s] (wind: 5; grow: growth + settle)")
        ->check(positive_up_to(3600.0));
    command->add_option("--warmup", arguments->warmup, "Wind simulated before the video [s]")
        ->check(finite_in(0.0, 3600.0))
        ->capture_default_str();
    command->add_option("--fps", arguments->fps, "Video frame rate")
        ->check(positive_up_to(240.0))
        ->capture_default_str();
    command->add_option("--frames", arguments->frames, "At most this many video frames")
        ->check(CLI::Range(std::int64_t{0}, std::int64_t{1} << 40));
    command
        ->add_option("--growth-seconds", arguments->growth_seconds,
                     "Grow clip: seedling to full tree [s]")
        ->check(positive_up_to(3600.0))
        ->capture_default_str();
    command->add_option("--settle", arguments->settle, "Grow clip: after full growth [s]")
        ->check(finite_in(0.0, 3600.0))
        ->capture_default_str();
    arguments->wind.add_options(*command, "breeze");
    command->add_option("--w", arguments->w, "Share of the global cage, equation (1)")
        ->check(finite_in(0.0, 1.0))
        ->capture_default_str();
    command->add_option("--wind-seed", arguments->wind_seed, "Seed of gusts and turbulence")
        ->capture_default_str();
    command->add_option("--width", arguments->width, "Picture width [pixels]")
        ->check(CLI::Range(2, 8192))
        ->capture_default_str();
    command->add_option("--height", arguments->height, "Picture height [pixels]")
        ->check(CLI::Range(2, 8192))
        ->capture_default_str();
    command->add_option("--yaw", arguments->yaw, "Camera turn about +Y [degrees]")
        ->check(finite_in(-3600.0, 3600.0))
        ->capture_default_str();
    command->add_option("--pitch", arguments->pitch, "Camera elevation [degrees]")
        ->check(finite_in(-89.0, 89.0))
        ->capture_default_str();
    command->add_flag("--cages", arguments->cages, "Draw the cages, coloured by level");
    command->add_flag("--skeleton-lines", arguments->skeleton_lines, "Draw the branch skeletons");
    command->add_flag("--flat", arguments->flat, "Flat shading (facets) instead of smooth");
    command->add_flag("--quiet", arguments->quiet, "No progress line");
    command->add_option("--out", arguments->out, "Picture, .png");
    command->add_option("--video", arguments->video, "Video: .mp4, .gif, .webm or .mkv (ffmpeg)");
    commands.push_back(
        {command, [command, arguments] { return run_render(*command, *arguments); }});
}

}  // namespace treecage::cli
