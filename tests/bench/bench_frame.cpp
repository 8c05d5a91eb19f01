// bench_frame: a whole frame (spring steps + controls + deformer + normals) on a ~250k-vertex
// tree, goal ≥ 300 frames/s on 2 cores; and a 10 s × 30 fps wind bake of the default tree
// (default preset, detail 1), goal ≤ 1 s. Medians, the stage split, the memory-bandwidth bound
// of the deformer measured in the same run, and the machine's load. --smoke: tiny sizes.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/timeline.hpp"

namespace {

using namespace treecage;
using bench::load_average;

Result<TreeModel> tree_with_about(std::size_t vertices, bool smoke) {
    const Result<TreeParameters> parameters = preset_parameters(default_preset_name());
    if (!parameters) return parameters.error();
    GenerateOptions options;
    options.detail = smoke ? 0.2f : 1.0f;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    if (!tree || smoke) return tree;
    // Vertex counts grow about as detail² (in steps: ring sides are whole numbers). Correct
    // toward the target, then step up until the tree has at least that many vertices.
    for (int i = 0; i < 2; ++i) {
        const double ratio = double(vertices) / double(tree->mesh.vertex_count());
        options.detail = static_cast<float>(options.detail * std::sqrt(ratio));
        tree = generate_tree(*parameters, options);
        if (!tree) return tree;
    }
    for (int i = 0; i < 20 && tree->mesh.vertex_count() < vertices; ++i) {
        options.detail *= 1.02f;
        tree = generate_tree(*parameters, options);
        if (!tree) return tree;
    }
    return tree;
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    std::printf("bench_frame%s\nload average at start: %s\n", smoke ? " (smoke)" : "",
                load_average().c_str());

    // ---- One frame of a big tree, live (the viewer's loop): 1/60 s of simulated time.
    const Result<TreeModel> big = tree_with_about(250'000, smoke);
    if (!big) {
        std::fprintf(stderr, "%s\n", big.error().message.c_str());
        return 1;
    }
    for (const auto& [depth, threads] :
         {std::pair{2, 1}, std::pair{2, 2}, std::pair{3, 1}, std::pair{3, 2}}) {
        TimelineSettings settings;
        settings.wind = WindSettings::strong();
        settings.rig.depth = depth;
        settings.threads = threads;
        Result<Timeline> timeline = Timeline::create(*big, settings);
        if (!timeline) {
            std::fprintf(stderr, "%s\n", timeline.error().message.c_str());
            return 1;
        }
        const int frames = smoke ? 3 : 300;
        std::vector<double> total, sim, deform;
        double t = 1.0;
        (void)timeline->simulate_to(t);
        for (int f = 0; f < frames; ++f) {
            t += 1.0 / 60.0;
            const auto start = std::chrono::steady_clock::now();
            if (Status s = timeline->advance_to(t); !s) {
                std::fprintf(stderr, "%s\n", s.error().message.c_str());
                return 1;
            }
            total.push_back(
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
            sim.push_back(timeline->last_frame_timings().sim_seconds);
            deform.push_back(timeline->last_frame_timings().deform_seconds);
        }
        const double frame = bench::median(total);
        const std::size_t traffic = timeline->binding().frame_traffic_bytes(true);
        const double bandwidth =
            bench::triad_bandwidth(std::size_t{64} << 20, threads, smoke ? 1 : 5);
        std::printf("\nframe: %zu vertices, depth %d (%zu cages), 1/60 s per frame, %d thread%s\n",
                    big->mesh.vertex_count(), depth, timeline->rig().cages.size(), threads,
                    threads > 1 ? "s" : "");
        bench::report("  frame (median)", 1e3 * frame, "ms");
        bench::report("  frames per second", 1.0 / frame, "1/s");
        bench::report("  sim (median)", 1e3 * bench::median(sim), "ms");
        bench::report("  deform + normals (median)", 1e3 * bench::median(deform), "ms");
        bench::report("  deformer traffic", double(traffic) / (1 << 20), "MiB");
        bench::report("  triad bandwidth, same run", bandwidth / 1e9, "GB/s");
        bench::report("  bandwidth bound of the deformer", 1e3 * double(traffic) / bandwidth, "ms");
        bench::report("  deform / bandwidth bound",
                      bench::median(deform) * bandwidth / double(traffic), "x");
    }

    // ---- A 10 s × 30 fps wind bake of the default tree.
    const Result<TreeParameters> parameters = preset_parameters(default_preset_name());
    GenerateOptions options;
    options.detail = smoke ? 0.2f : 1.0f;
    const Result<TreeModel> tree = generate_tree(*parameters, options);
    if (!tree) {
        std::fprintf(stderr, "%s\n", tree.error().message.c_str());
        return 1;
    }
    for (int threads : {1, 2}) {
        WindClipSettings clip_settings;
        clip_settings.duration_seconds = smoke ? 0.2 : 10.0;
        clip_settings.fps = 30.0;
        clip_settings.threads = threads;
        std::vector<double> total, setup, sim, deform;
        for (int r = 0; r < (smoke ? 1 : 5); ++r) {
            const Result<BakedClip> clip = bake_wind_clip(*tree, clip_settings);
            if (!clip) {
                std::fprintf(stderr, "%s\n", clip.error().message.c_str());
                return 1;
            }
            total.push_back(clip->timings.total_seconds);
            setup.push_back(clip->timings.setup_seconds);
            sim.push_back(clip->timings.sim_seconds);
            deform.push_back(clip->timings.deform_seconds);
        }
        std::printf(
            "\nbake: default tree '%s' (%zu vertices), %.1f s at 30 fps (%.0f frames), "
            "breeze, %.0f s warm-up, %d thread%s\n",
            std::string(default_preset_name()).c_str(), tree->mesh.vertex_count(),
            clip_settings.duration_seconds, clip_settings.duration_seconds * 30.0,
            clip_settings.warmup_seconds, threads, threads > 1 ? "s" : "");
        bench::report("  bake total (median)", bench::median(total), "s");
        bench::report("  setup: rig, binding, springs (median)", bench::median(setup), "s");
        bench::report("  sim (median)", bench::median(sim), "s");
        bench::report("  deform + normals (median)", bench::median(deform), "s");
    }
    std::printf("\nload average at end: %s\n", load_average().c_str());
    return 0;
}
