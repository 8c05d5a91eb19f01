// Binding a ~1M-vertex generated tree end to end (cages + every weight + adjacency), median of
// several runs; goal ≤ 2 s on 2 cores. Also the MVC work it holds (point·faces) and the rate
// achieved, end to end and for the MVC evaluations alone (same point sets, same cages).
// --smoke: a small tree, one run.

#include <omp.h>

#include <time.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/mean_value_coordinates.hpp"
#include "treecage/engine/generator.hpp"

namespace {

using namespace treecage;

template <class T>
T or_exit(Result<T> result) {
    if (!result) {
        std::fprintf(stderr, "%s\n", result.error().message.c_str());
        std::exit(1);
    }
    return std::move(*result);
}

TreeModel generate(const char* preset, std::size_t target) {
    const TreeParameters parameters = or_exit(preset_parameters(preset));
    GenerateOptions options;
    options.detail = 1.0f;
    for (int attempt = 0;; ++attempt) {
        TreeModel tree = or_exit(generate_tree(parameters, options));
        const std::size_t count = tree.mesh.vertex_count();
        if (count >= target || attempt == 6) return tree;
        options.detail *= std::min(4.0f, 1.02f * std::sqrt(float(target) / float(count)));
    }
}

// CPU time of the whole process (all threads): on a machine shared with other work it is what the
// work costs, whatever the waiting.
double process_cpu_seconds() {
    timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

// The cages a vertex is bound to: its branch's cage and that cage's ancestors.
std::vector<std::int32_t> chain_of(const CageRig& rig, std::int32_t cage) {
    std::vector<std::int32_t> chain;
    for (std::int32_t c = cage; c >= 0; c = rig.cages[c].parent)
        chain.push_back(c);
    return chain;
}

void run_case(const TreeModel& model, int depth, int segments, int repeats) {
    CageRigOptions rig_options;
    rig_options.depth = depth;
    rig_options.segments = segments;
    std::vector<double> cpu_times;
    const double seconds = bench::median_seconds(repeats, [&] {
        const double start = process_cpu_seconds();
        const CageRig rig = or_exit(build_cage_rig(model, rig_options));
        const Binding binding = or_exit(build_binding(model.mesh, rig, {}));
        if (binding.vertex_count() != model.mesh.vertex_count()) std::exit(1);
        cpu_times.push_back(process_cpu_seconds() - start);
    });
    const CageRig rig = or_exit(build_cage_rig(model, rig_options));

    // The same MVC evaluations alone, grouped as the binding groups them (by deepest cage).
    std::vector<std::vector<float>> points(rig.cages.size());
    double point_faces = 0.0;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        const std::int32_t cage = rig.branch_cage[model.mesh.branch_ids[v]];
        for (int axis = 0; axis < 3; ++axis)
            points[std::size_t(cage)].push_back(model.mesh.positions[v][axis]);
        for (std::int32_t c : chain_of(rig, cage))
            point_faces += double(rig.cages[c].triangles.size() / 3);
    }
    std::vector<float> weights;
    const double mvc_seconds = bench::median_seconds(repeats, [&] {
        for (std::size_t cage = 0; cage < rig.cages.size(); ++cage) {
            const std::size_t count = points[cage].size() / 3;
            if (count == 0) continue;
            for (std::int32_t c : chain_of(rig, std::int32_t(cage))) {
                weights.resize(count * rig.cages[c].vertex_count);
                mean_value_coordinates(points[cage], rig.cage_vertices(std::size_t(c)),
                                       rig.cages[c].triangles, weights);
            }
        }
    });
    const std::string name = "D=" + std::to_string(depth) + " S=" + std::to_string(segments);
    bench::report(name + ": cages", double(rig.cages.size()), "");
    bench::report(name + ": bind end to end (median)", seconds, "s");
    bench::report(name + ": bind CPU time, all threads (median)", bench::median(cpu_times), "s");
    bench::report(name + ": MVC point·faces", point_faces, "");
    bench::report(name + ": MVC alone (median)", mvc_seconds, "s");
    bench::report(name + ": MVC share of the binding", mvc_seconds / seconds, "");
    bench::report(name + ": point·faces/s end to end", point_faces / seconds, "1/s");
    bench::report(name + ": point·faces/s MVC alone", point_faces / mvc_seconds, "1/s");
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    const TreeModel model = generate("apple", smoke ? 20000 : 1000000);
    std::printf("apple: %zu vertices, %zu triangles, %zu branches, %d threads%s\n",
                model.mesh.vertex_count(), model.mesh.triangle_count(), model.branches.size(),
                omp_get_max_threads(), smoke ? " (smoke)" : "");
    const int repeats = smoke ? 1 : 5;
    run_case(model, 2, 1, repeats);
    if (!smoke) {
        run_case(model, 3, 1, repeats);
        run_case(model, 2, 4, repeats);
    }
    std::printf("machine shared with other builds: medians, noisy\n");
    return 0;
}
