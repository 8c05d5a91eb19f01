#pragma once
// What the sim tests share: a tree rigged, bound and given a spring model, and measurements of
// cage motion (absolute tip displacement through the deform API).

#include <gtest/gtest.h>

#include <memory>
#include <vector>

#include <glm/geometric.hpp>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/sim/spring_simulation.hpp"

namespace treecage::test {

/// A tree with its rig, binding and spring model (heap-held so the struct can move).
struct RiggedTree {
    TreeModel model;
    CageRig rig;
    std::unique_ptr<Binding> binding;
    std::unique_ptr<SpringModel> springs;
};

inline RiggedTree rig_tree(TreeModel model, int depth, const SpringSettings& settings = {},
                           float global_weight = 0.2f, int segments = 1) {
    RiggedTree t;
    t.model = std::move(model);
    CageRigOptions options;
    options.depth = depth;
    options.segments = segments;
    Result<CageRig> rig = build_cage_rig(t.model, options);
    EXPECT_TRUE(rig.ok()) << (rig ? "" : rig.error().message);
    t.rig = std::move(*rig);
    BindOptions bind;
    bind.global_weight = global_weight;
    Result<Binding> binding = build_binding(t.model.mesh, t.rig, bind);
    EXPECT_TRUE(binding.ok()) << (binding ? "" : binding.error().message);
    t.binding = std::make_unique<Binding>(std::move(*binding));
    Result<SpringModel> springs = SpringModel::build(t.model, t.rig, *t.binding, settings);
    EXPECT_TRUE(springs.ok()) << (springs ? "" : springs.error().message);
    t.springs = std::make_unique<SpringModel>(std::move(*springs));
    return t;
}

/// A generated preset tree at low detail (the structure does not depend on the detail).
inline TreeModel preset_tree(const char* preset, float detail = 0.25f, bool leaves = true) {
    Result<TreeParameters> parameters = preset_parameters(preset);
    EXPECT_TRUE(parameters.ok());
    GenerateOptions options;
    options.detail = detail;
    options.leaves = leaves;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    EXPECT_TRUE(tree.ok()) << (tree ? "" : tree.error().message);
    return std::move(*tree);
}

inline WindField make_wind(const WindSettings& settings, std::uint64_t seed = 1) {
    Result<WindField> wind = WindField::create(settings, seed);
    EXPECT_TRUE(wind.ok()) << (wind ? "" : wind.error().message);
    return std::move(*wind);
}

/// Mean of the last ring's vertices of cage c in a #K×3 array.
inline glm::vec3 tip_centroid(const SpringModel& springs, std::span<const float> values,
                              std::size_t cage) {
    const SpringCage& c = springs.cages()[cage];
    glm::vec3 sum(0.0f);
    for (std::uint32_t k = c.vertex_count - 4; k < c.vertex_count; ++k) {
        const float* p = values.data() + 3 * (c.first_vertex + k);
        sum += glm::vec3(p[0], p[1], p[2]);
    }
    return 0.25f * sum;
}

/// Absolute displacement of every cage vertex (#K×3) for the simulation's current controls.
inline std::vector<float> absolute_displacements(const Binding& binding,
                                                 const SpringSimulation& sim) {
    std::vector<float> controls(sim.controls().begin(), sim.controls().end());
    std::vector<float> positions(controls.size());
    cage_positions_from_controls(binding, controls, positions);
    const std::span<const float> rest = binding.cage_rest_positions();
    for (std::size_t i = 0; i < positions.size(); ++i)
        positions[i] -= rest[i];
    return positions;
}

/// Signed volume of cage c at absolute positions (#K×3): positive for a cage that is not
/// inverted (triangles counter-clockwise seen from outside).
inline double signed_volume(const CageRig& rig, std::span<const float> positions,
                            std::size_t cage) {
    const Cage& c = rig.cages[cage];
    double volume = 0.0;
    for (std::size_t t = 0; t < c.triangles.size(); t += 3) {
        auto p = [&](std::uint32_t k) {
            const float* q = positions.data() + 3 * (c.first_vertex + k);
            return glm::dvec3(q[0], q[1], q[2]);
        };
        const glm::dvec3 a = p(c.triangles[t]), b = p(c.triangles[t + 1]),
                         d = p(c.triangles[t + 2]);
        volume += glm::dot(a, glm::cross(b, d)) / 6.0;
    }
    return volume;
}

}  // namespace treecage::test
