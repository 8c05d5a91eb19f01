// treecage wind: bakes the tree swaying in the wind (spring simulation → cages → MVC deformer)
// and writes the clip, with a progress bar, a summary of the motion and where the time went.

#include <chrono>
#include <cstdio>
#include <memory>

#include "clip_output.hpp"
#include "treecage/engine/collisions.hpp"

namespace treecage::cli {
namespace {

struct WindCommandArguments {
    TreeArguments tree;
    WindArguments wind;
    ClipArguments clip;
    double seconds = 10.0;
    double warmup = 3.0;
    int depth = 3;
    int segments = 1;
    std::string collisions;  // report path, or empty
    bool collision_response = false;
    bool collision_leaves = false;
    int collision_passes = CollisionSettings{}.iterations;
};

int run_wind(const CLI::App& command, const WindCommandArguments& arguments) {
    using clock = std::chrono::steady_clock;
    const auto start = clock::now();
    Result<ClipInputs> inputs = prepare_clip_inputs(arguments.tree, arguments.wind, arguments.clip);
    if (!inputs) return report_error(command, inputs.error().message);
    const WindSettings* wind = &inputs->wind;
    const LoadedTree* loaded = &inputs->tree;
    const TreeModel& model = loaded->tree.model;

    WindClipSettings settings;
    settings.duration_seconds = arguments.seconds;
    settings.fps = arguments.clip.fps;
    settings.warmup_seconds = arguments.warmup;
    settings.wind = *wind;
    settings.springs.stiffness_scale = arguments.clip.stiffness;
    settings.rig.depth = arguments.depth;
    settings.rig.segments = arguments.segments;
    settings.global_weight = arguments.clip.w;
    settings.seed = arguments.clip.seed;
    settings.threads = arguments.clip.threads;
    settings.normals = arguments.clip.normals;
    const bool check_collisions = !arguments.collisions.empty() || arguments.collision_response;
    settings.collisions.enabled = check_collisions;
    settings.collisions.response = arguments.collision_response;
    settings.collisions.include_leaves = arguments.collision_leaves;
    settings.collisions.iterations = arguments.collision_passes;

    ProgressBar bar(arguments.clip.quiet);
    CollisionReport collisions(model.branches.size(), arguments.collision_leaves,
                               arguments.collision_response);
    // The glTF cage encoding builds its targets from the binding the clip was baked with.
    const bool cage_encoding = clip_file_kind(arguments.clip.out).ok() &&
                               *clip_file_kind(arguments.clip.out) == ClipFileKind::gltf &&
                               arguments.clip.encoding == "cage";
    std::unique_ptr<Binding> binding;
    Result<BakedClip> clip = bake_wind_clip(
        model, settings, [&bar](const BakeProgress& p) { bar(p); }, &collisions,
        cage_encoding ? &binding : nullptr);
    bar.finish();
    if (!clip) return report_error(command, clip.error().message);

    const auto write_start = clock::now();
    // The small files first; the clip last. A failure takes back what was written.
    OutputFiles outputs;
    if (!arguments.clip.picture.empty()) {
        if (Status drawn = write_clip_picture(model, *clip, 4, arguments.clip.picture); !drawn)
            return report_error(command, drawn.error().message);
        outputs.written(arguments.clip.picture);
    }
    if (!arguments.collisions.empty()) {
        if (Status saved = write_collision_report(collisions, arguments.collisions); !saved)
            return report_error(command, saved.error().message);
        outputs.written(arguments.collisions);
    }
    Result<WrittenClip> written = write_clip(model, *clip, arguments.clip, binding.get());
    if (!written) return report_error(command, written.error().message);
    outputs.commit();
    const auto end = clock::now();

    const float height = tree_height(model);
    const ClipMotion motion = measure_motion(model, *clip);
    std::printf("tree:      %s, %zu vertices, %zu branches, %.2f m tall\n",
                loaded->description.c_str(), model.mesh.vertex_count(), model.branches.size(),
                static_cast<double>(height));
    std::printf(
        "wind:      %s, %.1f m/s at 10 m, gusts %.2f × mean every %.0f s, turbulence "
        "%.2f, seed %llu\n",
        arguments.wind.preset.c_str(), static_cast<double>(wind->mean_speed),
        static_cast<double>(wind->gusts.strength),
        wind->gusts.rate > 0.0f ? 1.0 / static_cast<double>(wind->gusts.rate) : 0.0,
        static_cast<double>(wind->turbulence.intensity),
        static_cast<unsigned long long>(arguments.clip.seed));
    std::printf(
        "clip:      %llu frames at %g fps (%g s after a %g s warm-up), depth %d, "
        "w = %g\n",
        static_cast<unsigned long long>(clip->frame_count), arguments.clip.fps, arguments.seconds,
        arguments.warmup, arguments.depth, static_cast<double>(arguments.clip.w));
    std::printf(
        "motion:    largest sway %.3f m (%.1f%% of the height) at frame %llu, mean "
        "%.4f m\n",
        motion.max_displacement, 100.0 * motion.max_displacement / static_cast<double>(height),
        static_cast<unsigned long long>(motion.max_frame), motion.mean_displacement);
    print_timings(*clip, std::chrono::duration<double>(end - write_start).count(),
                  std::chrono::duration<double>(end - start).count());
    if (check_collisions) {
        const std::vector<PairSummary> worst = collisions.worst_pairs();
        std::printf("collisions: %llu of %llu frames, %zu branch pairs%s",
                    static_cast<unsigned long long>(collisions.frames_with_collisions()),
                    static_cast<unsigned long long>(collisions.frame_count()), worst.size(),
                    arguments.collision_response ? " (response on)" : "");
        if (!worst.empty())
            std::printf(", worst %s × %s %.1f mm deep at frame %llu",
                        model.branches[worst[0].branch_a].name.c_str(),
                        model.branches[worst[0].branch_b].name.c_str(),
                        1e3 * static_cast<double>(worst[0].max_depth),
                        static_cast<unsigned long long>(worst[0].max_depth_frame));
        std::printf("\n");
    }
    std::printf("wrote:     %s (%s; %s)\n", arguments.clip.out.c_str(),
                human_bytes(written->bytes).c_str(), written->details.c_str());
    if (!arguments.collisions.empty())
        std::printf("report:    %s (docs/collisions.md)\n", arguments.collisions.c_str());
    if (!arguments.clip.picture.empty())
        std::printf("picture:   %s (4 frames, first to last)\n", arguments.clip.picture.c_str());
    return 0;
}

}  // namespace

void add_wind_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<WindCommandArguments>();
    CLI::App* command =
        app.add_subcommand("wind", "Bake the tree swaying in the wind and write the clip");
    command->add_option("tree", arguments->tree.source, "File or preset name (default: apple)");
    command->add_option("--preset", arguments->tree.source, "Preset name (same as TREE)");
    arguments->tree.add_generator_options(*command, "--tree-seed");
    command->add_option("--seconds", arguments->seconds, "Length of the clip [s]")
        ->check(positive_up_to(86400.0))
        ->capture_default_str();
    command
        ->add_option("--warmup", arguments->warmup,
                     "Simulated before the first frame, so the clip starts in motion [s]")
        ->check(finite_in(0.0, 3600.0))
        ->capture_default_str();
    arguments->wind.add_options(*command, "strong");
    command->add_option("--depth", arguments->depth, "Cage levels (trunk, limbs, their branches…)")
        ->check(CLI::Range(1, 16))
        ->capture_default_str();
    command->add_option("--segments", arguments->segments, "Segments of each cage along its axis")
        ->check(CLI::Range(1, 64))
        ->capture_default_str();
    arguments->clip.add_options(*command);
    command->add_option(
        "--collisions", arguments->collisions,
        "Check every frame for crossing branches (Embree), write the report, .json");
    command->add_flag("--collision-response", arguments->collision_response,
                      "Push crossing branches apart in the simulation");
    command
        ->add_option("--collision-passes", arguments->collision_passes,
                     "With --collision-response: contact projection passes per frame (0 = forces "
                     "only)")
        ->check(CLI::Range(0, CollisionSettings::max_iterations))
        ->capture_default_str();
    command->add_flag("--collision-leaves", arguments->collision_leaves,
                      "Count leaves in the collision check");
    commands.push_back({command, [command, arguments] { return run_wind(*command, *arguments); }});
}

}  // namespace treecage::cli
