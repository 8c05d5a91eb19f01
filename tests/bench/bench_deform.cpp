// The per-frame deformer on a ~1M-vertex generated tree: median time per frame against the
// memory-bandwidth bound measured in the same run (bytes the frame must stream ÷ the bandwidth of
// a triad run between the frames), as the ratio of the medians and as the median of each frame's
// ratio to the triad pass right after it. The job is bandwidth-bound by design; the goal is ≤ 1.3×
// the bound. Frames of DeformPath::best (AVX-512 where the processor has it) and of
// DeformPath::avx2 alternate, so the two paths are compared on the same machine's minute.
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

double wall_seconds() {
    timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

// A STREAM triad a[i] = b[i] + s·c[i] over arrays far beyond the caches, run between the frames
// so that the bound and the frames see the same machine (other tenants come and go): one pass
// returns its wall time and, for one thread, its CPU time.
class Triad {
public:
    explicit Triad(std::size_t bytes_per_array)
        : a_(bytes_per_array / sizeof(float), 0.0f), b_(a_.size(), 1.0f), c_(a_.size(), 2.0f) {}
    double bytes() const { return 3.0 * double(a_.size() * sizeof(float)); }
    void run(int threads, double& wall, double& cpu) {
        const double start = wall_seconds(), start_cpu = thread_cpu_seconds();
        const std::ptrdiff_t n = std::ptrdiff_t(a_.size());
        float* const a = a_.data();
        const float *const b = b_.data(), *const c = c_.data();
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::ptrdiff_t i = 0; i < n; ++i)
            a[i] = b[i] + 0.5f * c[i];
        wall = wall_seconds() - start;
        cpu = thread_cpu_seconds() - start_cpu;
        if (a_[a_.size() / 2] != 2.0f) std::exit(1);  // keeps the loop
    }

private:
    std::vector<float> a_, b_, c_;
};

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

// One rig: frames with normals, frames of positions only (each by the best path and by the AVX2
// path) and triad passes alternate, `repeats` of each (after one of each to warm up); medians. The
// bound of a frame is the bytes it must stream ÷ the triad's bandwidth measured between those
// frames.
void run_case(const TreeModel& model, const char* label, int depth, int segments, int threads,
              int repeats, Triad& triad) {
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
    // Frame kinds: with normals and positions only by DeformPath::best, the same by
    // DeformPath::avx2; then the triad.
    constexpr int kinds = 4, triad_kind = kinds;
    const auto with_normals = [](int kind) { return kind % 2 == 0; };
    const auto path = [](int kind) { return kind < 2 ? DeformPath::best : DeformPath::avx2; };
    std::vector<double> wall[kinds + 1], cpu[kinds + 1];
    for (int frame = 0; frame <= repeats; ++frame) {
        animate(*binding, height, frame, controls);
        for (int kind = 0; kind < kinds; ++kind) {
            DeformJob job;
            job.binding = &*binding;
            job.controls = controls;
            job.positions = positions;
            if (with_normals(kind)) job.normals = normals;
            job.threads = threads;
            job.path = path(kind);
            const double start = wall_seconds(), start_cpu = thread_cpu_seconds();
            if (!job.Run()) std::exit(1);
            if (frame == 0) continue;
            wall[kind].push_back(wall_seconds() - start);
            cpu[kind].push_back(thread_cpu_seconds() - start_cpu);
        }
        double triad_wall = 0.0, triad_cpu = 0.0;
        triad.run(threads, triad_wall, triad_cpu);
        if (frame == 0) continue;
        wall[triad_kind].push_back(triad_wall);
        cpu[triad_kind].push_back(triad_cpu);
    }
    const std::string name = std::string(label) + " D=" + std::to_string(depth) +
                             " S=" + std::to_string(segments) + " " + std::to_string(threads) + "T";
    const double bandwidth = triad.bytes() / bench::median(wall[triad_kind]);
    bench::report(name + ": triad between the frames", bandwidth / 1e9, "GB/s");
    for (int kind = 0; kind < 2; ++kind) {
        const double bytes = double(binding->frame_traffic_bytes(with_normals(kind)));
        const double bound = bytes / bandwidth;
        const double seconds = bench::median(wall[kind]);
        const std::string case_name = name + (with_normals(kind) ? " pos+normals" : " positions");
        bench::report(case_name + ": frame (median)", seconds * 1e3, "ms");
        bench::report(case_name + ": bytes per vertex", bytes / double(binding->vertex_count()),
                      "B");
        bench::report(case_name + ": bandwidth bound", bound * 1e3, "ms");
        bench::report(case_name + ": frame / bound", seconds / bound, "x");
        // Paired: each frame against the triad pass that ran right after it (the same moment's
        // machine), median over the frames. Neighbours' traffic comes and goes within a run; a
        // frame and the triad next to it see the same, where the two medians may not.
        std::vector<double> paired(wall[kind].size());
        for (std::size_t i = 0; i < paired.size(); ++i)
            paired[i] = wall[kind][i] / (bytes / (triad.bytes() / wall[triad_kind][i]));
        bench::report(case_name + ": frame / bound, paired (median)", bench::median(paired), "x");
        if (threads == 1) {
            // On a machine shared with other work a single-threaded frame's CPU time is what it
            // would take alone (it excludes the time the thread waits for a core).
            const double cpu_bandwidth = triad.bytes() / bench::median(cpu[triad_kind]);
            const double frame_cpu = bench::median(cpu[kind]);
            bench::report(case_name + ": frame CPU time (median)", frame_cpu * 1e3, "ms");
            bench::report(case_name + ": frame CPU time / CPU-time bound",
                          frame_cpu / (bytes / cpu_bandwidth), "x");
        }
        // The AVX2 path's frames of the same kind, run right after these: its frame ÷ bound, and
        // the best path's time ÷ its time frame by frame (median; 1 where best is AVX2).
        const int avx2 = kind + 2;
        bench::report(case_name + ": AVX2 path, frame / bound", bench::median(wall[avx2]) / bound,
                      "x");
        std::vector<double> speed(wall[kind].size());
        for (std::size_t i = 0; i < speed.size(); ++i)
            speed[i] = (threads == 1 ? cpu[kind][i] / cpu[avx2][i] : wall[kind][i] / wall[avx2][i]);
        bench::report(case_name + (threads == 1 ? ": best / AVX2 path, CPU time, paired (median)"
                                                : ": best / AVX2 path, paired (median)"),
                      bench::median(speed), "x");
    }
    bench::report(name + ": normals' share (median difference)",
                  (bench::median(wall[0]) - bench::median(wall[1])) * 1e3, "ms");
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    const std::size_t target = smoke ? 20000 : 1000000;
    const int repeats = smoke ? 3 : 41;
    const TreeModel model = generate("apple", target);
    std::printf("apple: %zu vertices, %zu triangles, %zu branches%s\n", model.mesh.vertex_count(),
                model.mesh.triangle_count(), model.branches.size(), smoke ? " (smoke)" : "");
    std::printf("load average at the start: %s\n", bench::load_average().c_str());
    // Triad arrays far beyond the caches, as the binding is (tens of MB).
    Triad triad(smoke ? (std::size_t{8} << 20) : (std::size_t{64} << 20));
    const int threads = omp_get_max_threads();
    run_case(model, "apple", 2, 1, threads, repeats, triad);
    run_case(model, "apple", 2, 1, 1, repeats, triad);
    if (!smoke) run_case(model, "apple", 3, 2, threads, repeats, triad);
    std::printf("load average at the end: %s; machine shared with other work: compare the ratios\n",
                bench::load_average().c_str());
    return 0;
}
