// bench_collisions: the per-frame collision check of a ~100k-triangle tree in a storm on 2 cores
// (goal ≤ 5 ms a frame). Per frame, back to back in one process: the check with its broad phase;
// a bare rtcIntersect1 over the SAME reduced rays (the edges and spans that check traced); the
// check tracing every edge whole (broad phase off); a bare rtcIntersect1 over every edge. The two
// checks must agree bit for bit. The ray stage alone, too: right after each check, its rays
// traced again as the check traces them and bare, on the same scene, neither with the scene
// update (the goal's other reading). Then the scene's refit against a rebuild, and the response
// on the same storm. Medians over the clip's frames, and the machine's load.
// --smoke: a tiny tree, a few frames.

#include <chrono>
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
    std::uint64_t at = 0;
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
    options.broad_phase = false;
    Result<CollisionDetector> whole = CollisionDetector::create(*tree, options);
    if (!whole) return fail(whole.error());
    options.broad_phase = true;
    options.threads = 1;
    Result<CollisionDetector> single = CollisionDetector::create(*tree, options);
    if (!single) return fail(single.error());
    options.threads = threads;
    options.update = SceneUpdate::rebuild;
    Result<CollisionDetector> rebuild = CollisionDetector::create(*tree, options);
    if (!rebuild) return fail(rebuild.error());
    std::printf(
        "tree: birch bark, detail %.2f: %zu vertices, %zu triangles, %zu edges, %zu branches, "
        "%zu broad-phase stretches; %llu storm frames, %d threads\n",
        static_cast<double>(generate.detail), tree->mesh.vertex_count(), refit->triangle_count(),
        refit->ray_count(), refit->branch_count(), refit->stretch_count(),
        static_cast<unsigned long long>(clip->frame_count), threads);

    // Per frame, back to back: the check with its broad phase, a bare rtcIntersect1 over the
    // same rays (the edges and spans that check traced), the check tracing every edge whole
    // (the broad phase off), and a bare rtcIntersect1 over every edge. The two checks must give
    // the same contacts, bit for bit.
    const int repeats = smoke ? 3 : static_cast<int>(3 * clip->frame_count);
    FrameCollisions result, full, one;
    std::uint64_t contacts = 0, colliding = 0, bare_hits = 0, traced = 0, mismatches = 0;
    std::vector<double> check, bare, check_all, bare_all, check_single, traced_fraction;
    std::vector<double> rays_check, rays_bare;
    bool failed = false;
    double check_cpu = 0.0;
    const auto seconds = [](auto&& body) {
        const auto start = std::chrono::steady_clock::now();
        body();
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    };
    for (int r = -1; r < repeats; ++r) {  // r = -1: warm-up
        const std::span<const float> positions = frame(static_cast<std::uint64_t>(r + 1));
        const double cpu0 = cpu_seconds();
        const double t_check = seconds([&] { failed |= !refit->check(positions, result); });
        const double cpu1 = cpu_seconds();
        // The ray stage alone: the check's rays traced again as the check traces them, then
        // bare, on the same scene (no update, no broad phase).
        const double t_rays = seconds([&] { failed |= !refit->retrace_last_check(false); });
        const double t_rays_bare = seconds([&] { failed |= !refit->retrace_last_check(true); });
        const double t_bare = seconds([&] {
            Result<std::uint64_t> hits =
                refit->trace_bare(positions, CollisionDetector::BareRays::last_check);
            if (!hits)
                failed = true;
            else
                bare_hits += r >= 0 ? *hits : 0;
        });
        const double t_check_all = seconds([&] { failed |= !whole->check(positions, full); });
        const double t_bare_all = seconds([&] { failed |= !whole->trace_bare(positions); });
        const double t_single = seconds([&] { failed |= !single->check(positions, one); });
        if (r < 0) continue;
        failed |= result.rays != refit->ray_count();  // the check answers every edge
        check.push_back(t_check);
        rays_check.push_back(t_rays);
        rays_bare.push_back(t_rays_bare);
        bare.push_back(t_bare);
        check_all.push_back(t_check_all);
        bare_all.push_back(t_bare_all);
        check_single.push_back(t_single);
        check_cpu += cpu1 - cpu0;
        traced += result.traced;
        traced_fraction.push_back(static_cast<double>(result.traced) /
                                  static_cast<double>(result.rays));
        contacts += result.contacts.size();
        colliding += result.contacts.empty() ? 0 : 1;
        bool same =
            result.contacts.size() == full.contacts.size() && result.crossings == full.crossings;
        for (std::size_t i = 0; same && i < result.contacts.size(); ++i) {
            const BranchContact &x = result.contacts[i], &y = full.contacts[i];
            same = x.branch_a == y.branch_a && x.branch_b == y.branch_b && x.point == y.point &&
                   x.depth == y.depth && x.normal == y.normal && x.crossings == y.crossings &&
                   x.vertex_a == y.vertex_a && x.vertex_b == y.vertex_b;
        }
        mismatches += same ? 0 : 1;
    }
    check_cpu /= repeats;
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
    const double m_check = bench::median(check), m_bare = bench::median(bare);
    const double m_check_all = bench::median(check_all), m_bare_all = bench::median(bare_all);

    bench::report("check per frame (refit, broad phase), median", m_check * 1e3, "ms (goal <= 5)");
    bench::report("  process CPU time per check (all threads)", check_cpu * 1e3, "ms");
    bench::report("  of which scene refit", update_refit * 1e3, "ms");
    bench::report("  rays traced (the broad phase's), mean per frame",
                  static_cast<double>(traced) / repeats, "rays");
    bench::report("  of the edges, median per frame", bench::median(traced_fraction), "");
    bench::report("bare rtcIntersect1, the SAME reduced rays, incl. refit", m_bare * 1e3, "ms");
    bench::report("throughput ratio check / bare (same rays)", m_bare / m_check, "(goal >= 0.7)");
    const double m_rays = bench::median(rays_check), m_rays_bare = bench::median(rays_bare);
    // The goal's other reading: the ray stage alone (labels within the report's 48 columns).
    bench::report("ray stage only: the check's rays, no update", m_rays * 1e3, "ms");
    bench::report("ray stage only: bare rtcIntersect1, no update", m_rays_bare * 1e3, "ms");
    bench::report("throughput ratio, ray stage only: check / bare", m_rays_bare / m_rays,
                  "(goal >= 0.7, ray-stage reading)");
    bench::report("check tracing every edge whole (broad phase off)", m_check_all * 1e3, "ms");
    bench::report("bare rtcIntersect1, every edge, incl. refit", m_bare_all * 1e3, "ms");
    bench::report("throughput ratio, every edge: check / bare", m_bare_all / m_check_all, "");
    bench::report("speed-up of the broad phase (same run)", m_check_all / m_check, "x");
    // What the broad phase buys against Embree alone: the check (broad phase, refit included)
    // answers every edge; bare rtcIntersect1 traces every edge (refit included). Edges per
    // second answered ÷ edges per second traced bare; > 1: the check answers them faster.
    const double edges = static_cast<double>(refit->ray_count());
    bench::report("every-edge ratio: check (broad) / bare all edges",
                  (edges / m_check) / (edges / m_bare_all), "(edges/s answered / traced bare)");
    bench::report("check with the broad phase on 1 thread (same run)",
                  bench::median(check_single) * 1e3, "ms");
    std::printf("broad phase vs every edge: %llu of %d frames differ (must be 0)\n",
                static_cast<unsigned long long>(mismatches), repeats);
    bench::report("scene rebuild per frame", update_rebuild * 1e3, "ms");
    bench::report("check per frame (rebuild)", check_rebuild * 1e3, "ms");
    bench::report("refit speed-up over rebuild (update)", update_rebuild / update_refit, "x");
    bench::report("refit speed-up over rebuild (whole check)", check_rebuild / m_check, "x");
    std::printf("frames with collisions in the timed checks: %llu; contacts %llu; bare hits %llu\n",
                static_cast<unsigned long long>(colliding),
                static_cast<unsigned long long>(contacts),
                static_cast<unsigned long long>(bare_hits));
    if (mismatches != 0) {
        std::fprintf(stderr, "bench_collisions: the broad phase changed the result\n");
        return 1;
    }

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
