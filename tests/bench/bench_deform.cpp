// The per-frame deformer on a ~1M-vertex generated tree: median time per frame against the
// memory-bandwidth bound measured in the same run (bytes the frame must stream ÷ triad
// bandwidth). The job is bandwidth-bound by design; the goal is ≤ 1.3× the bound.
// --smoke: a small tree, a few frames.

#include <omp.h>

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
              int repeats, double triad) {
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
        const double seconds = bench::median_seconds(repeats, [&] {
            animate(*binding, height, frame++, controls);
            if (!job.Run()) std::exit(1);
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
    const double triad = triad_before;
    run_case(model, "apple", 2, 1, threads, repeats, triad);
    if (!smoke) {
        run_case(model, "apple", 3, 2, threads, repeats, triad);
        run_case(model, "apple", 2, 1, 1, repeats, bench::triad_bandwidth(triad_bytes, 1, 21));
    }
    const double triad_after = bench::triad_bandwidth(triad_bytes, threads, smoke ? 3 : 21);
    bench::report("triad bandwidth (after)", triad_after / 1e9, "GB/s");
    std::printf("ratios use the triad measured before; machine shared with other builds: noisy\n");
    return 0;
}
