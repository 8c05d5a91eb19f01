// Generator benchmark: time to grow each preset at the detail that gives about a million
// vertices (the issue asks for under 2 s, Release), at detail 1 and at ~250k vertices, and the
// detail → vertex-count table that docs/generator.md quotes.
//
// The ratio puts the time against a one-thread memory triad measured in the same run: how many
// times longer generation takes than streaming the output's bytes through memory once
// (the generator is single-threaded, so the triad is too). Where first-touch page faults are
// slow (VMs), GLIBC_TUNABLES=glibc.malloc.hugetlb=1 shows the generator's own cost.

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/model/validate.hpp"

namespace {

using treecage::GenerateOptions;
using treecage::TreeModel;
using treecage::TreeParameters;

struct Case {
    const char* preset;
    float detail;
};

std::size_t output_bytes(const TreeModel& tree) {
    const treecage::Mesh& m = tree.mesh;
    return m.positions.size() * sizeof(m.positions[0]) + m.normals.size() * sizeof(m.normals[0]) +
           m.uvs.size() * sizeof(m.uvs[0]) + m.indices.size() * sizeof(m.indices[0]) +
           m.branch_ids.size() * sizeof(m.branch_ids[0]) +
           m.materials.size() * sizeof(m.materials[0]);
}

TreeModel grow(const TreeParameters& parameters, float detail, bool leaves) {
    GenerateOptions options;
    options.detail = detail;
    options.leaves = leaves;
    treecage::Result<TreeModel> tree = treecage::generate_tree(parameters, options);
    if (!tree) {
        std::fprintf(stderr, "bench_generator: %s\n", tree.error().message.c_str());
        std::exit(1);
    }
    return std::move(tree).value();
}

}  // namespace

int main(int argc, char** argv) {
    using namespace treecage::bench;
    if (smoke_mode(argc, argv)) {
        for (const std::string& preset : treecage::preset_names()) {
            const TreeModel tree = grow(*treecage::preset_parameters(preset), 0.25f, true);
            const treecage::Status status = treecage::validate(tree, preset);
            if (!status) {
                std::fprintf(stderr, "bench_generator: %s\n", status.error().message.c_str());
                return 1;
            }
            report("smoke " + preset + " vertices", static_cast<double>(tree.mesh.vertex_count()),
                   "");
        }
        return 0;
    }

    std::printf("detail -> vertices (seed 1; with leaves / bark only)\n");
    for (const std::string& preset : treecage::preset_names()) {
        const TreeParameters parameters = *treecage::preset_parameters(preset);
        for (float detail : {0.1f, 0.25f, 0.5f, 1.0f, 2.0f, 3.0f, 3.5f, 4.0f, 5.5f, 8.5f, 10.5f}) {
            const std::size_t with = grow(parameters, detail, true).mesh.vertex_count();
            const std::size_t without = grow(parameters, detail, false).mesh.vertex_count();
            std::printf("  %-6s detail %5.2f  %10zu  %10zu\n", preset.c_str(), detail, with,
                        without);
        }
    }

    const double triad = triad_bandwidth(64u << 20, 1, 9);
    report("memory triad, 1 thread", triad / 1e9, "GB/s");
    const std::vector<Case> cases = {{"apple", 1.0f}, {"apple", 3.5f}, {"apple", 10.5f},
                                     {"birch", 1.0f}, {"birch", 2.0f}, {"birch", 5.5f}};
    for (const Case& c : cases) {
        const TreeParameters parameters = *treecage::preset_parameters(c.preset);
        std::size_t vertices = 0, bytes = 0;
        const double seconds = median_seconds(7, [&] {
            const TreeModel tree = grow(parameters, c.detail, true);
            vertices = tree.mesh.vertex_count();
            bytes = output_bytes(tree);
        });
        const std::string name =
            std::string(c.preset) + " detail " + std::to_string(c.detail).substr(0, 4);
        report(name + " vertices", static_cast<double>(vertices), "");
        report(name + " generate (median of 7)", seconds * 1e3, "ms");
        report(name + " ratio to triad of its output",
               seconds / (static_cast<double>(bytes) / triad), "x");
    }
    return 0;
}
