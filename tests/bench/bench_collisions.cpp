// bench_collisions: the per-frame collision check of a ~100k-triangle tree in a storm on 2 cores
// (goal ≤ 5 ms a frame), against the same edge rays traced with a bare rtcIntersect1 on the same
// scene in the same run (goal: the diagnostic keeps ≥ 0.7 of that throughput), and the scene's
// refit against a rebuild per frame. Medians over the clip's frames, and the machine's load.
// --smoke: a tiny tree, a few frames.

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <sys/resource.h>

#include <glm/geometric.hpp>

#include "benchmark_support.hpp"
#include "treecage/engine/collisions.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/timeline.hpp"

namespace {

using namespace treecage;
using bench::load_average;

// CPU time of the process, all threads [s]: on a loaded machine the wall time says more
// about the neighbours than about the check; CPU time / threads is its unloaded wall time
// (an upper bound: waiting threads may spin).
double cpu_seconds() {
    rusage usage{};
    ::getrusage(RUSAGE_SELF, &usage);
    return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
           1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

int fail(const Error& e) {
    std::fprintf(stderr, "bench_collisions: %s\n", e.message.c_str());
    return 1;
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    std::printf("bench_collisions%s\nload average at start: %s\n", smoke ? " (smoke)" : "",
                load_average().c_str());
    const int threads = 2;

    // Birch bark at the detail that gives about 100k triangles (0.1 for the smoke run).
    Result<TreeParameters> parameters = preset_parameters("birch");
    if (!parameters) return fail(parameters.error());
    GenerateOptions generate;
    generate.detail = smoke ? 0.1f : 1.0f;
    generate.leaves = false;
    Result<TreeModel> tree = generate_tree(*parameters, generate);
    if (!tree) return fail(tree.error());
    // Triangle counts grow about as detail²: two corrections land within a few percent.
    for (int i = 0; i < 2 && !smoke; ++i) {
        const double ratio = 100'000.0 / static_cast<double>(tree->mesh.triangle_count());
        generate.detail = static_cast<float>(generate.detail * std::sqrt(ratio));
        tree = generate_tree(*parameters, generate);
        if (!tree) return fail(tree.error());
    }

    // A storm clip's frames, so the scene moves as it does in a bake.
    WindClipSettings clip_settings;
    clip_settings.duration_seconds = smoke ? 0.2 : 2.0;
    clip_settings.fps = 15.0;
    clip_settings.warmup_seconds = 1.0;
    clip_settings.wind = WindSettings::storm();
    clip_settings.threads = threads;
    clip_settings.normals = false;
    Result<BakedClip> clip = bake_wind_clip(*tree, clip_settings);
    if (!clip) return fail(clip.error());
    const std::size_t floats = 3 * clip->vertex_count;
    auto frame = [&](std::uint64_t f) {
        return std::span<const float>(clip->positions.data() + (f % clip->frame_count) * floats,
                                      floats);
    };

    CollisionOptions options;
    options.threads = threads;
    Result<CollisionDetector> refit = CollisionDetector::create(*tree, options);
    if (!refit) return fail(refit.error());
    options.update = SceneUpdate::rebuild;
    Result<CollisionDetector> rebuild = CollisionDetector::create(*tree, options);
    if (!rebuild) return fail(rebuild.error());
    std::printf(
        "tree: birch bark, detail %.2f: %zu vertices, %zu triangles, %zu edge rays, "
        "%zu branches; %llu storm frames, %d threads\n",
        static_cast<double>(generate.detail), tree->mesh.vertex_count(), refit->triangle_count(),
        refit->ray_count(), refit->branch_count(),
        static_cast<unsigned long long>(clip->frame_count), threads);

    const int repeats = smoke ? 3 : static_cast<int>(3 * clip->frame_count);
    FrameCollisions result;
    std::uint64_t at = 0, contacts = 0, colliding = 0, bare_hits = 0;
    bool failed = false;
    const double cpu_start = cpu_seconds();
    const double check = bench::median_seconds(repeats, [&] {
        if (!refit->check(frame(at++), result)) failed = true;
        contacts += result.contacts.size();
        colliding += result.contacts.empty() ? 0 : 1;
    });
    const double check_cpu = (cpu_seconds() - cpu_start) / (repeats + 1);
    at = 0;
    const double bare = bench::median_seconds(repeats, [&] {
        Result<std::uint64_t> hits = refit->trace_bare(frame(at++));
        if (!hits)
            failed = true;
        else
            bare_hits += *hits;
    });
    at = 0;
    const double update_refit = bench::median_seconds(repeats, [&] {
        if (!refit->update_scene(frame(at++))) failed = true;
    });
    at = 0;
    const double update_rebuild = bench::median_seconds(repeats, [&] {
        if (!rebuild->update_scene(frame(at++))) failed = true;
    });
    at = 0;
    const double check_rebuild = bench::median_seconds(repeats, [&] {
        if (!rebuild->check(frame(at++), result)) failed = true;
    });
    if (failed) {
        std::fprintf(stderr, "bench_collisions: a check failed\n");
        return 1;
    }

    bench::report("check per frame (refit), median", check * 1e3, "ms (goal <= 5)");
    bench::report("  process CPU time per check (all threads)", check_cpu * 1e3, "ms");
    bench::report("  of which scene refit", update_refit * 1e3, "ms");
    bench::report("bare rtcIntersect1, same rays, incl. refit", bare * 1e3, "ms");
    bench::report("throughput ratio check / bare", bare / check, "(goal >= 0.7)");
    bench::report("tracing only: ratio (bare - refit) / (check - refit)",
                  (bare - update_refit) / (check - update_refit), "");
    bench::report("scene rebuild per frame", update_rebuild * 1e3, "ms");
    bench::report("check per frame (rebuild)", check_rebuild * 1e3, "ms");
    bench::report("refit speed-up over rebuild (update)", update_rebuild / update_refit, "x");
    bench::report("refit speed-up over rebuild (whole check)", check_rebuild / check, "x");
    bench::report("rays per second (check)", static_cast<double>(refit->ray_count()) / check,
                  "rays/s");
    std::printf("frames with collisions in the timed checks: %llu; contacts %llu; bare hits %llu\n",
                static_cast<unsigned long long>(colliding),
                static_cast<unsigned long long>(contacts),
                static_cast<unsigned long long>(bare_hits));

    // The response: the same storm and seed with and without it, frames with collisions and
    // the mean change of the branch tips (the vertex of each branch farthest from its base).
    WindClipSettings respond = clip_settings;
    respond.collisions.enabled = true;
    CollisionReport without, with;
    Result<BakedClip> plain = bake_wind_clip(*tree, respond, {}, &without);
    if (!plain) return fail(plain.error());
    respond.collisions.response = true;
    Result<BakedClip> pushed = bake_wind_clip(*tree, respond, {}, &with);
    if (!pushed) return fail(pushed.error());
    const Mesh& mesh = tree->mesh;
    std::vector<std::uint32_t> tips(tree->branches.size(), 0);
    std::vector<float> reach(tree->branches.size(), -1.0f);
    for (std::uint32_t v = 0; v < mesh.vertex_count(); ++v) {
        const std::uint32_t b = mesh.branch_ids[v];
        const glm::vec3 d = mesh.positions[v] - tree->branches[b].skeleton.front().position;
        if (glm::dot(d, d) > reach[b]) reach[b] = glm::dot(d, d), tips[b] = v;
    }
    double change = 0.0, motion = 0.0;
    for (std::uint64_t f = 0; f < plain->frame_count; ++f)
        for (std::uint32_t v : tips) {
            const float* p = plain->positions.data() + f * floats + 3 * std::size_t{v};
            const float* q = pushed->positions.data() + f * floats + 3 * std::size_t{v};
            change += std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                                (p[2] - q[2]) * (p[2] - q[2]));
            const glm::vec3 rest = mesh.positions[v];
            motion +=
                std::sqrt((p[0] - rest.x) * (p[0] - rest.x) + (p[1] - rest.y) * (p[1] - rest.y) +
                          (p[2] - rest.z) * (p[2] - rest.z));
        }
    const double samples = static_cast<double>(plain->frame_count * tips.size());
    std::printf(
        "response (projection: %d passes, margin %.3f m; forces: strength %.1f, hold %.2f s, "
        "look-ahead %.1f frames), same storm and seed:\n",
        respond.collisions.iterations, static_cast<double>(respond.collisions.separation_margin),
        static_cast<double>(respond.collisions.strength),
        static_cast<double>(respond.collisions.hold_seconds),
        static_cast<double>(respond.collisions.lookahead_frames));
    const auto contact_count = [](const CollisionReport& r) {
        std::size_t n = 0;
        for (const CollisionReport::Frame& f : r.frames())
            n += f.contacts.size();
        return n;
    };
    std::printf("  contacts over the clip: %zu without, %zu with\n", contact_count(without),
                contact_count(with));
    std::printf("  bake with collision checks: %.2f s without the response, %.2f s with\n",
                plain->timings.total_seconds, pushed->timings.total_seconds);
    std::printf("  frames with collisions: %llu of %llu without, %llu with (goal: -90%%)\n",
                static_cast<unsigned long long>(without.frames_with_collisions()),
                static_cast<unsigned long long>(without.frame_count()),
                static_cast<unsigned long long>(with.frames_with_collisions()));
    std::printf("  pairs: %zu without, %zu with; pairs crossing at rest (left out): %zu\n",
                without.worst_pairs().size(), with.worst_pairs().size(),
                without.rest_contacts().size());
    bench::report("  mean tip-position change", change / samples, "m");
    bench::report("  mean tip motion (from rest)", motion / samples, "m");
    std::printf("load average at end: %s\n", load_average().c_str());
    return 0;
}
