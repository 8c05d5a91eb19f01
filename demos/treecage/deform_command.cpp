// treecage deform: the paper's interactive edits, scripted. Builds the cages,
// binds the tree, applies EDITS.json to the cage vertices and writes the
// deformed tree (and a before/after picture). Prints how well each limb kept
// its shape.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>

#include "cli.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_carrier.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/engine/cage_overlay.hpp"
#include "treecage/engine/shape_metrics.hpp"
#include "treecage/engine/software_renderer.hpp"

namespace treecage::cli {
namespace {

struct DeformArguments {
    TreeArguments tree;
    float w = 0.2f;
    int depth = 2;
    int segments = 1;
    std::string branch;  // local deformation of one branch (its name), or empty
    std::string edits;
    std::string out;
    std::string picture;
};

Result<std::uint32_t> find_branch(const TreeModel& model, const std::string& name) {
    for (std::size_t b = 0; b < model.branches.size(); ++b)
        if (model.branches[b].name == name) return static_cast<std::uint32_t>(b);
    return Error{"--branch: the tree has no branch named '" + name + "'"};
}

Image render_view(const Mesh& mesh, const CageRig& rig, std::span<const float> cage_positions,
                  const Camera& camera, RenderOptions options) {
    options.line_sets = cage_line_sets(rig, cage_positions);
    Result<Image> image = render_tree(mesh, options, camera);
    return image ? std::move(image).value() : Image{};
}

int run_deform(const CLI::App& command, const DeformArguments& arguments) {
    using clock = std::chrono::steady_clock;
    Result<LoadedTree> loaded = load_tree_argument(arguments.tree);
    if (!loaded) return report_error(command, loaded.error().message);
    const TreeModel& model = loaded->tree.model;

    CageRigOptions rig_options;
    rig_options.depth = arguments.depth;
    rig_options.segments = arguments.segments;
    Result<CageRig> rig = Error{};
    if (arguments.branch.empty()) {
        rig = build_cage_rig(model, rig_options);
    } else {
        Result<std::uint32_t> branch = find_branch(model, arguments.branch);
        if (!branch) return report_error(command, branch.error().message);
        rig = build_branch_cage_rig(model, *branch, rig_options);
    }
    if (!rig) return report_error(command, rig.error().message);

    Result<std::vector<CageEdit>> edits = read_cage_edits(arguments.edits, *rig, model);
    if (!edits) return report_error(command, edits.error().message);

    const auto bind_start = clock::now();
    BindOptions bind_options;
    bind_options.global_weight = arguments.w;
    Result<Binding> binding = build_binding(model.mesh, *rig, bind_options);
    if (!binding) return report_error(command, binding.error().message);
    const double bind_seconds = std::chrono::duration<double>(clock::now() - bind_start).count();

    Result<CageCarrier> carrier = CageCarrier::build(*rig, *binding);
    if (!carrier) return report_error(command, carrier.error().message);
    std::vector<float> offsets(3 * binding->control_count(), 0.0f);
    apply_cage_edits(*edits, *carrier, offsets);
    std::vector<float> cage_positions(offsets.size()), controls(offsets.size());
    carrier->carry(offsets, cage_positions);
    controls_from_cage_positions(*binding, cage_positions, controls);

    TreeModel deformed = model;
    DeformJob job;
    job.binding = &*binding;
    job.controls = controls;
    job.positions = {&deformed.mesh.positions[0].x, 3 * deformed.mesh.vertex_count()};
    job.normals = {&deformed.mesh.normals[0].x, 3 * deformed.mesh.vertex_count()};
    if (Status ran = job.Run(); !ran) return report_error(command, ran.error().message);

    // The picture before the tree: one file to take back if the tree cannot be written.
    OutputFiles outputs;
    if (!arguments.picture.empty()) {
        RenderOptions options;
        options.width = 960;
        options.height = 960;
        // Frame the trees and their cages, before and after, so no cage runs off the picture.
        std::vector<glm::vec3> both(model.mesh.positions);
        both.insert(both.end(), deformed.mesh.positions.begin(), deformed.mesh.positions.end());
        for (const std::vector<float>* cage : {&rig->rest_vertices, &cage_positions})
            for (std::size_t i = 0; i + 2 < cage->size(); i += 3)
                both.emplace_back((*cage)[i], (*cage)[i + 1], (*cage)[i + 2]);
        const Camera camera = frame_points(both, 20.0f, 10.0f, 1.0f);
        const Image before = render_view(model.mesh, *rig, rig->rest_vertices, camera, options);
        const Image after = render_view(deformed.mesh, *rig, cage_positions, camera, options);
        if (Status written = write_png(side_by_side({before, after}, 8), arguments.picture);
            !written)
            return report_error(command, written.error().message);
        outputs.written(arguments.picture);
    }
    if (Status saved = save_tree(deformed, arguments.out); !saved)
        return report_error(command, saved.error().message);
    outputs.commit();

    std::printf("tree:      %s\n", loaded->description.c_str());
    std::printf("rig:       %zu cages, depth %d, %d segment(s), w = %g\n", rig->cages.size(),
                arguments.depth, arguments.segments, static_cast<double>(arguments.w));
    std::printf("binding:   %zu vertices, %zu cage vertices, %.3f s\n", binding->vertex_count(),
                binding->control_count(), bind_seconds);
    std::printf("edits:     %zu from %s\n", edits->size(), arguments.edits.c_str());
    const std::vector<BranchShapeError> shape = limb_shape_errors(model, deformed.mesh.positions);
    if (!shape.empty()) {
        std::vector<double> values;
        for (const BranchShapeError& e : shape)
            values.push_back(e.relative_rms);
        std::sort(values.begin(), values.end());
        std::printf(
            "limb shape: RMS off the best similarity / limb length over %zu limbs: "
            "median %.4f, max %.4f\n",
            values.size(), values[values.size() / 2], values.back());
    }
    std::printf("wrote:     %s\n", arguments.out.c_str());
    if (!arguments.picture.empty())
        std::printf("picture:   %s (before | after)\n", arguments.picture.c_str());

    return 0;
}

}  // namespace

void add_deform_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<DeformArguments>();
    CLI::App* command = app.add_subcommand("deform",
                                           "Bind a tree to its cages, move cage "
                                           "vertices as EDITS.json says, write it");
    command->add_option("tree", arguments->tree.source, "File or preset name (default: apple)");
    command->add_option("--preset", arguments->tree.source, "Preset name (same as TREE)");
    arguments->tree.add_generator_options(*command);
    command->add_option("--w", arguments->w, "Share of the global cage, equation (1)")
        ->check(finite_in(0.0, 1.0))
        ->capture_default_str();
    command->add_option("--depth", arguments->depth, "Cage levels: 2 = trunk + limbs (the paper)")
        ->check(CLI::Range(1, 16))
        ->capture_default_str();
    command->add_option("--segments", arguments->segments, "Segments of each cage along its axis")
        ->check(CLI::Range(1, 64))
        ->capture_default_str();
    command->add_option("--branch", arguments->branch,
                        "Local deformation: one cage around this branch and its sub-branches");
    command->add_option("--edit", arguments->edits, "Cage edits, JSON (docs/cage-edits.md)")
        ->required();
    command->add_option("--out", arguments->out, "Deformed tree: .glb, .gltf or .obj")->required();
    command->add_option("--picture", arguments->picture, "Before/after picture, .png");
    commands.push_back(
        {command, [command, arguments] { return run_deform(*command, *arguments); }});
}

}  // namespace treecage::cli
