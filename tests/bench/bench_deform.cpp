// The per-frame deformer on a ~1M-vertex generated tree: median time per frame against the
// memory-bandwidth bound measured in the same run (bytes the frame must stream ÷ triad
// bandwidth). The job is bandwidth-bound by design; the goal is ≤ 1.3× the bound.
// --smoke: a small tree, a few frames.

#include <omp.h>

#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"

namespace {

using namespace treecage;

// The preset at the smallest detail (of a few tries) that gives at least `target` vertices.
TreeModel generate(const char* preset, std::size_t target) {
    Result<TreeParameters> parameters = preset_parameters(preset);
    if (!parameters) {
        std::fprintf(stderr, "%s\n", parameters.error().message.c_str());
        std::exit(1);
    }
    GenerateOptions options;
    options.detail = 1.0f;
    for (int attempt = 0;; ++attempt) {
        Result<TreeModel> tree = generate_tree(*parameters, options);
        if (!tree) {
            std::fprintf(stderr, "%s\n", tree.error().message.c_str());
            std::exit(1);
        }
        const std::size_t count = tree->mesh.vertex_count();
        if (count >= target || attempt == 6) return std::move(*tree);
        // Vertices grow about with detail² (ring sides × rings); aim a little above.
        options.detail *= std::min(4.0f, 1.02f * std::sqrt(float(target) / float(count)));
    }
}

double thread_cpu_seconds() {
    timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

// A single-threaded STREAM triad timed by the thread's CPU time, median of `repeats`: the
// bandwidth to compare a single-threaded frame's CPU time with when other work shares the cores.
double cpu_time_triad(std::size_t bytes_per_array, int repeats) {
    const std::size_t n = bytes_per_array / sizeof(float);
    std::vector<float> a(n, 0.0f), b(n, 1.0f), c(n, 2.0f);
    std::vector<double> times;
    for (int r = 0; r <= repeats; ++r) {
        const double start = thread_cpu_seconds();
        for (std::size_t i = 0; i < n; ++i)
            a[i] = b[i] + 0.5f * c[i];
        if (r > 0) times.push_back(thread_cpu_seconds() - start);  // the first one warms up
    }
    if (a[n / 2] != 2.0f) std::exit(1);  // keeps the loop
    return 3.0 * double(n * sizeof(float)) / bench::median(times);
}

// Controls of frame f: the trunk cage swaying, every other cage wobbling a little.
void animate(const Binding& binding, float height, int frame, std::vector<float>& controls) {
    const float time = 0.04f * float(frame);
    for (std::size_t c = 0; c < binding.cage_count(); ++c) {
        const BoundCage& cage = binding.cages()[c];
        for (std::uint32_t k = 0; k < cage.vertex_count; ++k) {
            const std::size_t i = 3 * (std::size_t{cage.first_control} + k);
            const float phase = time + 0.37f * float(c) + 0.11f * float(k);
            const float amplitude = (c == 0 ? 0.1f * float(k / 4) : 0.01f) * height;
            controls[i] = amplitude * std::sin(phase);
            controls[i + 1] = 0.0f;
            controls[i + 2] = amplitude * std::cos(1.3f * phase);
        }
    }
}

void run_case(const TreeModel& model, const char* label, int depth, int segments, int threads,
              int repeats, double triad, double cpu_triad = 0.0) {
    CageRigOptions rig_options;
    rig_options.depth = depth;
    rig_options.segments = segments;
    Result<CageRig> rig = build_cage_rig(model, rig_options);
    if (!rig) {
        std::fprintf(stderr, "%s\n", rig.error().message.c_str());
        std::exit(1);
    }
    Result<Binding> binding = build_binding(model.mesh, *rig, {});
    if (!binding) {
        std::fprintf(stderr, "%s\n", binding.error().message.c_str());
        std::exit(1);
    }
    const float height = tree_height(model);
    std::vector<float> controls(3 * binding->control_count());
    std::vector<float> positions(3 * binding->vertex_count()), normals(positions.size());
    int frame = 0;
    for (bool with_normals : {true, false}) {
        DeformJob job;
        job.binding = &*binding;
        job.controls = controls;
        job.positions = positions;
        if (with_normals) job.normals = normals;
        job.threads = threads;
        // Wall time, and the CPU time of the frames: on a machine shared with other work a
        // single-threaded frame's CPU time is what it would take alone (it excludes the time the
        // thread waits for a core), so the 1-thread case reports both.
        std::vector<double> cpu_times;
        const double seconds = bench::median_seconds(repeats, [&] {
            animate(*binding, height, frame++, controls);
            const double start = thread_cpu_seconds();
            if (!job.Run()) std::exit(1);
            cpu_times.push_back(thread_cpu_seconds() - start);
        });
        const double bytes = double(binding->frame_traffic_bytes(with_normals));
        const double bound = bytes / triad;
        const std::string name = std::string(label) + " D=" + std::to_string(depth) +
                                 " S=" + std::to_string(segments) + " " + std::to_string(threads) +
                                 "T" + (with_normals ? " pos+normals" : " positions");
        bench::report(name + ": frame (median)", seconds * 1e3, "ms");
        bench::report(name + ": bytes per vertex", bytes / double(binding->vertex_count()), "B");
        bench::report(name + ": bandwidth bound", bound * 1e3, "ms");
        bench::report(name + ": frame / bound", seconds / bound, "x");
        if (cpu_triad > 0.0) {
            const double cpu = bench::median(cpu_times);
            bench::report(name + ": frame CPU time (median)", cpu * 1e3, "ms");
            bench::report(name + ": frame CPU time / CPU-time bound", cpu / (bytes / cpu_triad),
                          "x");
        }
    }
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    const std::size_t target = smoke ? 20000 : 1000000;
    const int repeats = smoke ? 3 : 41;
    const TreeModel model = generate("apple", target);
    std::printf("apple: %zu vertices, %zu triangles, %zu branches%s\n", model.mesh.vertex_count(),
                model.mesh.triangle_count(), model.branches.size(), smoke ? " (smoke)" : "");
    // Triad arrays far beyond the caches, as the binding is (tens of MB).
    const std::size_t triad_bytes = smoke ? (std::size_t{8} << 20) : (std::size_t{64} << 20);
    const int threads = omp_get_max_threads();
    const double triad_before = bench::triad_bandwidth(triad_bytes, threads, smoke ? 3 : 21);
    bench::report("triad bandwidth (before)", triad_before / 1e9, "GB/s");
    run_case(model, "apple", 2, 1, threads, repeats, triad_before);
    const double triad_one = bench::triad_bandwidth(triad_bytes, 1, smoke ? 3 : 21);
    bench::report("triad bandwidth, 1 thread", triad_one / 1e9, "GB/s");
    const double triad_cpu = cpu_time_triad(triad_bytes, smoke ? 3 : 21);
    bench::report("triad bandwidth, 1 thread, by CPU time", triad_cpu / 1e9, "GB/s");
    run_case(model, "apple", 2, 1, 1, repeats, triad_one, triad_cpu);
    if (!smoke) run_case(model, "apple", 3, 2, threads, repeats, triad_before);
    const double triad_after = bench::triad_bandwidth(triad_bytes, threads, smoke ? 3 : 21);
    bench::report("triad bandwidth (after)", triad_after / 1e9, "GB/s");
    std::printf("ratios use the triad measured before; machine shared with other builds: noisy\n");
    return 0;
}
