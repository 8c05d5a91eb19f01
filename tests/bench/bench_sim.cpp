// bench_sim: the cost of one spring step per cage vertex, as a median and as a ratio to a plain
// damped-spring loop over the same number of vertices measured in the same run (the machine is
// shared: ratios travel, absolute times do not). --smoke runs a tiny tree once.

#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/sim/spring_simulation.hpp"

namespace {

using namespace treecage;
using bench::load_average;

// The reference: per vertex and axis, v += dt·(−k·x − c·v), x += dt·v. What any particle loop
// must do at least; the spring step adds carrying, wind, drag, edges and the parent's inertia.
double reference_seconds_per_step(std::size_t vertices, int repeats) {
    std::vector<float> x(3 * vertices, 0.01f), v(3 * vertices, 0.0f);
    const float dt = 0.01f, k = 400.0f, c = 2.0f;
    volatile float sink = 0.0f;
    const int steps = 200;
    const double seconds = bench::median_seconds(repeats, [&] {
        for (int s = 0; s < steps; ++s)
            for (std::size_t i = 0; i < x.size(); ++i) {
                v[i] += dt * (-k * x[i] - c * v[i]);
                x[i] += dt * v[i];
            }
        sink = sink + x[0];
    });
    return seconds / steps;
}

struct Case {
    const char* preset;
    int depth;
};

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    std::printf("bench_sim: spring step cost per cage vertex%s\n", smoke ? " (smoke)" : "");
    std::printf("load average at start: %s\n", load_average().c_str());
    const std::vector<Case> cases =
        smoke ? std::vector<Case>{{"apple", 2}}
              : std::vector<Case>{{"apple", 3}, {"apple", 4}, {"birch", 3}, {"birch", 4}};
    const int repeats = smoke ? 1 : 9;
    const Result<WindField> wind = WindField::create(WindSettings::storm(), 1);
    for (const Case& c : cases) {
        GenerateOptions options;
        options.detail = smoke ? 0.1f : 0.25f;  // the branch structure does not depend on it
        const Result<TreeModel> tree = generate_tree(*preset_parameters(c.preset), options);
        if (!tree) {
            std::fprintf(stderr, "%s\n", tree.error().message.c_str());
            return 1;
        }
        CageRigOptions rig_options;
        rig_options.depth = c.depth;
        const Result<CageRig> rig = build_cage_rig(*tree, rig_options);
        if (!rig) {
            std::fprintf(stderr, "%s\n", rig.error().message.c_str());
            return 1;
        }
        Result<Binding> binding = build_binding(tree->mesh, *rig, {});
        if (!binding) {
            std::fprintf(stderr, "%s\n", binding.error().message.c_str());
            return 1;
        }
        const Result<SpringModel> springs = SpringModel::build(*tree, *rig, *binding, {});
        if (!springs) {
            std::fprintf(stderr, "%s\n", springs.error().message.c_str());
            return 1;
        }
        std::size_t dynamic = 0;
        for (float m : springs->vertex_masses())
            dynamic += m > 0.0f;
        const double reference = reference_seconds_per_step(springs->vertex_count(), repeats);
        std::printf("\n%s, depth %d: %zu cages, %zu cage vertices (%zu simulated), dt = %.2f ms\n",
                    c.preset, c.depth, springs->cage_count(), springs->vertex_count(), dynamic,
                    1e3 * springs->substep());
        for (int threads : {1, 2}) {
            SpringSimulation sim(*springs, threads);
            (void)sim.advance_to(1.0, *wind);  // spin up into motion
            const int steps = smoke ? 10 : 120;
            const double seconds = bench::median_seconds(repeats, [&] {
                (void)sim.advance_to(sim.time() + steps * springs->substep(), *wind);
            });
            const double per_step = seconds / steps;
            const std::string tag = std::to_string(threads) + " thread" + (threads > 1 ? "s" : "");
            bench::report("  step, " + tag + " (median)", 1e6 * per_step, "us");
            bench::report("  per cage vertex, " + tag,
                          1e9 * per_step / double(springs->vertex_count()), "ns");
            bench::report("  per simulated second, " + tag, 1e3 * per_step / springs->substep(),
                          "ms");
            bench::report("  step / reference loop, " + tag, per_step / reference, "x");
        }
    }
    std::printf("\nload average at end: %s\n", load_average().c_str());
    return 0;
}
