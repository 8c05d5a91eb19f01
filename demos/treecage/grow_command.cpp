// treecage grow: bakes a time-lapse from the seedling to the full tree (the growth schedule
// scales every branch's cage about its base; the springs add secondary motion, and wind can
// play over it) and writes the clip.

#include <chrono>
#include <cstdio>
#include <memory>

#include "clip_output.hpp"

namespace treecage::cli {
namespace {

struct GrowCommandArguments {
    TreeArguments tree;
    WindArguments wind;
    ClipArguments clip;
    double seconds = 12.0;  // growing
    double settle = 2.0;    // after it is full grown
    double steepness = 6.0;
    bool sag = true;
    int segments = 1;
};

int run_grow(const CLI::App& command, const GrowCommandArguments& arguments) {
    using clock = std::chrono::steady_clock;
    const auto start = clock::now();
    Result<ClipInputs> inputs = prepare_clip_inputs(arguments.tree, arguments.wind, arguments.clip);
    if (!inputs) return report_error(command, inputs.error().message);
    const WindSettings* wind = &inputs->wind;
    const LoadedTree* loaded = &inputs->tree;
    const TreeModel& model = loaded->tree.model;

    GrowthClipSettings settings;
    settings.growth.growth_seconds = static_cast<float>(arguments.seconds);
    settings.growth.steepness = static_cast<float>(arguments.steepness);
    settings.growth.sag = arguments.sag;
    settings.settle_seconds = arguments.settle;
    settings.fps = arguments.clip.fps;
    settings.wind = *wind;
    settings.springs.stiffness_scale = arguments.clip.stiffness;
    settings.segments = arguments.segments;
    settings.global_weight = arguments.clip.w;
    settings.seed = arguments.clip.seed;
    settings.threads = arguments.clip.threads;
    settings.normals = arguments.clip.normals;

    ProgressBar bar(arguments.clip.quiet);
    Result<BakedClip> clip =
        bake_growth_clip(model, settings, [&bar](const BakeProgress& p) { bar(p); });
    bar.finish();
    if (!clip) return report_error(command, clip.error().message);

    const auto write_start = clock::now();
    OutputFiles outputs;  // the picture first; taken back if the clip cannot be written
    if (!arguments.clip.picture.empty()) {
        if (Status drawn = write_clip_picture(model, *clip, 5, arguments.clip.picture); !drawn)
            return report_error(command, drawn.error().message);
        outputs.written(arguments.clip.picture);
    }
    Result<WrittenClip> written = write_clip(model, *clip, arguments.clip, nullptr);
    if (!written) return report_error(command, written.error().message);
    outputs.commit();
    const auto end = clock::now();

    std::printf("tree:      %s, %zu vertices, %zu branches, %.2f m tall\n",
                loaded->description.c_str(), model.mesh.vertex_count(), model.branches.size(),
                static_cast<double>(tree_height(model)));
    std::printf("growth:    %g s growing + %g s settling, steepness %g, sag %s\n",
                arguments.seconds, arguments.settle, arguments.steepness,
                arguments.sag ? "on" : "off");
    std::printf("wind:      %s, %.1f m/s at 10 m\n", arguments.wind.preset.c_str(),
                static_cast<double>(wind->mean_speed));
    std::printf("clip:      %llu frames at %g fps, every branch its own cage, w = %g\n",
                static_cast<unsigned long long>(clip->frame_count), arguments.clip.fps,
                static_cast<double>(arguments.clip.w));
    print_timings(*clip, std::chrono::duration<double>(end - write_start).count(),
                  std::chrono::duration<double>(end - start).count());
    std::printf("wrote:     %s (%s; %s)\n", arguments.clip.out.c_str(),
                human_bytes(written->bytes).c_str(), written->details.c_str());
    if (!arguments.clip.picture.empty())
        std::printf("picture:   %s (5 frames, seedling to full tree)\n",
                    arguments.clip.picture.c_str());
    return 0;
}

}  // namespace

void add_grow_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<GrowCommandArguments>();
    CLI::App* command = app.add_subcommand(
        "grow", "Bake a time-lapse from the seedling to the full tree and write the clip");
    command->add_option("tree", arguments->tree.source, "File or preset name (default: apple)");
    command->add_option("--preset", arguments->tree.source, "Preset name (same as TREE)");
    arguments->tree.add_generator_options(*command, "--tree-seed");
    command
        ->add_option("--seconds", arguments->seconds, "Time from the seedling to the full tree [s]")
        ->check(positive_up_to(3600.0))
        ->capture_default_str();
    command->add_option("--settle", arguments->settle, "Clip time after the tree is full grown [s]")
        ->check(finite_in(0.0, 3600.0))
        ->capture_default_str();
    command
        ->add_option("--steepness", arguments->steepness, "Logistic steepness of the growth curves")
        ->check(positive_up_to(50.0))
        ->capture_default_str();
    command->add_flag("!--no-sag", arguments->sag, "No gravity sag of growing shoots");
    arguments->wind.add_options(*command, "calm");
    command->add_option("--segments", arguments->segments, "Segments of each cage along its axis")
        ->check(CLI::Range(1, 64))
        ->capture_default_str();
    arguments->clip.add_options(*command);
    commands.push_back({command, [command, arguments] { return run_grow(*command, *arguments); }});
}

}  // namespace treecage::cli
