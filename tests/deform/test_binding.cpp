// The binding: equation (1) with the blend and the cage carrying folded into the weights.
// Properties: the rest pose is reproduced, affine maps of the cages are reproduced for any w,
// edits stay in their subtree, the trunk carries the crown, children follow parents, and the
// seam between a limb and the trunk stays closed under a strong trunk bend.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/mat3x3.hpp>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"

namespace treecage {
namespace {

struct Bound {
    CageRig rig;
    Binding binding;
};

// seam_width: the collar (binding.hpp); 0 gives the paper's equation (1) everywhere.
Bound bind_tree(const TreeModel& model, int depth, int segments, float w, float seam_width) {
    CageRigOptions rig_options;
    rig_options.depth = depth;
    rig_options.segments = segments;
    Result<CageRig> rig = build_cage_rig(model, rig_options);
    EXPECT_TRUE(rig) << rig.error().message;
    BindOptions options;
    options.global_weight = w;
    options.seam_width = seam_width;
    Result<Binding> binding = build_binding(model.mesh, *rig, options);
    EXPECT_TRUE(binding) << binding.error().message;
    return {std::move(*rig), std::move(*binding)};
}

std::vector<glm::vec3> deform(const Binding& binding, std::span<const float> controls) {
    std::vector<glm::vec3> positions(binding.vertex_count());
    DeformJob job;
    job.binding = &binding;
    job.controls = controls;
    job.positions = {reinterpret_cast<float*>(positions.data()), 3 * positions.size()};
    const Status status = job.Run();
    EXPECT_TRUE(status) << status.error().message;
    return positions;
}

// Controls that put every cage vertex at map(its rest position).
template <class Map>
std::vector<float> controls_for(const Binding& binding, Map map) {
    const std::span<const float> rest = binding.cage_rest_positions();
    std::vector<float> targets(rest.size()), controls(rest.size());
    for (std::size_t i = 0; i < rest.size(); i += 3) {
        const glm::vec3 p = map(glm::vec3(rest[i], rest[i + 1], rest[i + 2]));
        targets[i] = p.x;
        targets[i + 1] = p.y;
        targets[i + 2] = p.z;
    }
    controls_from_cage_positions(binding, targets, controls);
    return controls;
}

// Sets cage c's controls (displacements from the carried rest) to `offset` for every vertex.
void offset_cage(const Binding& binding, std::size_t c, glm::vec3 offset,
                 std::vector<float>& controls) {
    const BoundCage& cage = binding.cages()[c];
    for (std::uint32_t k = 0; k < cage.vertex_count; ++k)
        for (int axis = 0; axis < 3; ++axis)
            controls[3 * (cage.first_control + k) + std::size_t(axis)] = offset[axis];
}

std::size_t cage_of_branch(const CageRig& rig, std::uint32_t branch) {
    for (std::size_t c = 0; c < rig.cages.size(); ++c)
        if (rig.cages[c].branch == branch) return c;
    ADD_FAILURE() << "no cage for branch " << branch;
    return 0;
}

bool in_subtree(const TreeModel& model, std::uint32_t branch, std::uint32_t root) {
    for (std::int32_t b = std::int32_t(branch); b >= 0; b = model.branches[b].parent)
        if (std::uint32_t(b) == root) return true;
    return false;
}

TreeModel apple(float detail) {
    Result<TreeParameters> parameters = preset_parameters("apple");
    EXPECT_TRUE(parameters);
    GenerateOptions options;
    options.detail = detail;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    EXPECT_TRUE(tree) << tree.error().message;
    return std::move(*tree);
}

TEST(Binding, RestPoseIsReproduced) {
    const TreeModel model = test::small_tree();
    const float height = tree_height(model);
    for (int depth : {2, 3})
        for (int segments : {1, 2, 4})
            for (float w : {0.0f, 0.2f, 0.3f, 0.7f, 1.0f}) {
                Bound bound = bind_tree(model, depth, segments, w, w == 0.3f ? 0.0f : 2.0f);
                // Zero controls are the rest pose, bit for bit.
                const std::vector<float> zero(3 * bound.binding.control_count(), 0.0f);
                const std::vector<glm::vec3> rest = deform(bound.binding, zero);
                for (std::size_t v = 0; v < rest.size(); ++v)
                    ASSERT_EQ(rest[v], model.mesh.positions[v]) << "vertex " << v;
                // The weights themselves reproduce each vertex from the rest cages: moving every
                // cage vertex to the origin moves every mesh vertex there.
                const std::vector<glm::vec3> collapsed =
                    deform(bound.binding,
                           controls_for(bound.binding, [](glm::vec3) { return glm::vec3(0.0f); }));
                float worst = 0.0f;
                for (const glm::vec3& p : collapsed)
                    worst = std::max(worst, glm::length(p));
                EXPECT_LE(worst, 1e-5f * height)
                    << "depth " << depth << ", segments " << segments << ", w " << w;
            }
}

TEST(Binding, GeneratedPresetRestPoseIsReproduced) {
    for (const char* preset : {"apple", "birch"}) {
        Result<TreeParameters> parameters = preset_parameters(preset);
        ASSERT_TRUE(parameters);
        GenerateOptions generate;
        generate.detail = 0.5f;
        Result<TreeModel> tree = generate_tree(*parameters, generate);
        ASSERT_TRUE(tree) << tree.error().message;
        const TreeModel& model = *tree;
        const float height = tree_height(model);
        for (int depth : {2, 3})
            for (float w : {0.2f, 0.3f}) {
                Bound bound = bind_tree(model, depth, 1, w, 2.0f);
                const std::vector<glm::vec3> collapsed =
                    deform(bound.binding,
                           controls_for(bound.binding, [](glm::vec3) { return glm::vec3(0.0f); }));
                float worst = 0.0f;
                for (const glm::vec3& p : collapsed)
                    worst = std::max(worst, glm::length(p));
                EXPECT_LE(worst, 1e-5f * height)
                    << preset << ", depth " << depth << ", w " << w << ", "
                    << model.mesh.vertex_count() << " vertices";
            }
    }
}

TEST(Binding, AffineMapsOfAllCagesMoveTheMeshByTheMap) {
    const TreeModel model = test::small_tree();
    const float height = tree_height(model);
    const glm::mat3 rotation =
        glm::mat3(glm::rotate(glm::mat4(1.0f), 0.9f, glm::normalize(glm::vec3(1, -2, 0.5f))));
    const glm::mat3 shear_scale = glm::mat3(1.3f, 0.2f, 0.0f, 0.0f, 0.8f, -0.3f, 0.1f, 0.0f, 1.1f);
    const glm::mat3 map = rotation * shear_scale;
    const glm::vec3 translation = {0.4f, -1.0f, 2.0f};
    for (int depth : {2, 3})
        for (int segments : {1, 2})
            for (float w : {0.0f, 0.2f, 0.5f, 1.0f})
                for (float seam_width : {0.0f, 2.0f}) {
                    Bound bound = bind_tree(model, depth, segments, w, seam_width);
                    const std::vector<glm::vec3> moved =
                        deform(bound.binding, controls_for(bound.binding, [&](glm::vec3 p) {
                                   return map * p + translation;
                               }));
                    float worst = 0.0f;
                    for (std::size_t v = 0; v < moved.size(); ++v)
                        worst = std::max(
                            worst,
                            glm::distance(moved[v], map * model.mesh.positions[v] + translation));
                    EXPECT_LE(worst, 1e-5f * height)
                        << "depth " << depth << ", segments " << segments << ", w " << w
                        << ", seam " << seam_width;
                }
}

TEST(Binding, LocalEditMovesOnlyItsSubtree) {
    const TreeModel model = test::small_tree();
    const float w = 0.3f;
    for (int depth : {2, 3})
        for (float seam_width : {0.0f, 2.0f}) {
            Bound bound = bind_tree(model, depth, 2, w, seam_width);
            const std::uint32_t limb = 1;  // carries the twig, branch 3
            const std::size_t cage = cage_of_branch(bound.rig, limb);
            const glm::vec3 offset = {0.2f, -0.1f, 0.3f};
            std::vector<float> controls(3 * bound.binding.control_count(), 0.0f);
            offset_cage(bound.binding, cage, offset, controls);
            const std::vector<glm::vec3> moved = deform(bound.binding, controls);
            for (std::size_t v = 0; v < moved.size(); ++v) {
                const std::uint32_t branch = model.mesh.branch_ids[v];
                if (in_subtree(model, branch, limb)) {
                    // Partition of unity: a uniform offset of the local cage moves its subtree by
                    // its share (1 − w), whatever the depth (deeper cages are carried along); the
                    // collar lets the limb's base stay with the trunk.
                    if (seam_width == 0.0f) {
                        EXPECT_LT(
                            glm::distance(moved[v], model.mesh.positions[v] + (1.0f - w) * offset),
                            1e-6f)
                            << "vertex " << v;
                    }
                } else {
                    EXPECT_EQ(moved[v], model.mesh.positions[v]) << "vertex " << v;
                }
            }
            // One corner alone: the subtree bends, the rest stays exactly.
            std::fill(controls.begin(), controls.end(), 0.0f);
            const std::uint32_t corner = bound.binding.cages()[cage].first_control + 5;
            controls[3 * corner] = 0.5f;
            const std::vector<glm::vec3> bent = deform(bound.binding, controls);
            std::size_t moved_count = 0;
            for (std::size_t v = 0; v < bent.size(); ++v) {
                if (in_subtree(model, model.mesh.branch_ids[v], limb))
                    moved_count += bent[v] != model.mesh.positions[v] ? 1 : 0;
                else
                    EXPECT_EQ(bent[v], model.mesh.positions[v]) << "vertex " << v;
            }
            EXPECT_GT(moved_count, 0u);
        }
}

TEST(Binding, TrunkEditReachesTheWholeCrown) {
    const TreeModel model = test::small_tree();
    const float height = tree_height(model);
    for (int depth : {2, 3})
        for (float w : {0.2f, 0.3f}) {
            Bound bound = bind_tree(model, depth, 1, w, 2.0f);
            // Translating the global cage alone carries everything with it, exactly.
            std::vector<float> controls(3 * bound.binding.control_count(), 0.0f);
            const glm::vec3 t = {0.3f, 0.1f, -0.2f};
            offset_cage(bound.binding, 0, t, controls);
            std::vector<glm::vec3> moved = deform(bound.binding, controls);
            for (std::size_t v = 0; v < moved.size(); ++v)
                EXPECT_LT(glm::distance(moved[v], model.mesh.positions[v] + t), 1e-6f)
                    << "vertex " << v;

            // Bending it (the top ring sideways by 30% of the height) moves every branch.
            std::fill(controls.begin(), controls.end(), 0.0f);
            const BoundCage& global = bound.binding.cages()[0];
            const glm::vec3 sideways = {0.3f * height, 0.0f, 0.0f};
            for (std::uint32_t k = global.vertex_count - 4; k < global.vertex_count; ++k)
                for (int axis = 0; axis < 3; ++axis)
                    controls[3 * (global.first_control + k) + std::size_t(axis)] = sideways[axis];
            moved = deform(bound.binding, controls);
            for (std::size_t v = 0; v < moved.size(); ++v)
                if (model.mesh.branch_ids[v] != 0) {
                    EXPECT_GT(glm::distance(moved[v], model.mesh.positions[v]),
                              0.2f * glm::length(sideways))
                        << "vertex " << v << " of branch " << model.mesh.branch_ids[v];
                }
        }
}

TEST(Binding, ChildCagesFollowTheirParent) {
    const TreeModel model = test::small_tree();
    const float w = 0.2f;
    Bound bound = bind_tree(model, 3, 1, w, 0.0f);
    const std::size_t limb_cage = cage_of_branch(bound.rig, 1);
    const std::size_t twig_cage = cage_of_branch(bound.rig, 3);
    ASSERT_EQ(bound.rig.cages[twig_cage].parent, std::int32_t(limb_cage));

    const glm::vec3 t = {-0.1f, 0.25f, 0.05f};
    std::vector<float> controls(3 * bound.binding.control_count(), 0.0f);
    offset_cage(bound.binding, limb_cage, t, controls);
    std::vector<float> positions(controls.size());
    cage_positions_from_controls(bound.binding, controls, positions);
    const std::span<const float> rest = bound.binding.cage_rest_positions();
    for (std::size_t c = 0; c < bound.binding.cage_count(); ++c) {
        const BoundCage& cage = bound.binding.cages()[c];
        const bool follows = c == limb_cage || c == twig_cage;
        for (std::uint32_t k = 0; k < cage.vertex_count; ++k)
            for (std::size_t axis = 0; axis < 3; ++axis) {
                const std::size_t i = 3 * (cage.first_control + k) + axis;
                EXPECT_NEAR(positions[i] - rest[i], follows ? t[int(axis)] : 0.0f, 1e-6f)
                    << "cage " << c << ", vertex " << k;
            }
    }
    // The mesh: the limb's vertices get their share (1 − w), the twig's too, since the twig
    // cage is carried: w(1 − w) + (1 − w)² = 1 − w.
    const std::vector<glm::vec3> moved = deform(bound.binding, controls);
    for (std::size_t v = 0; v < moved.size(); ++v) {
        const std::uint32_t branch = model.mesh.branch_ids[v];
        const glm::vec3 expected =
            model.mesh.positions[v] + (branch == 1 || branch == 3 ? (1.0f - w) * t : glm::vec3(0));
        EXPECT_LT(glm::distance(moved[v], expected), 1e-6f) << "vertex " << v;
    }
    // Round trip through absolute positions.
    std::vector<float> again(controls.size());
    controls_from_cage_positions(bound.binding, positions, again);
    for (std::size_t i = 0; i < again.size(); ++i)
        EXPECT_NEAR(again[i], controls[i], 1e-6f);
}

// Distance from a point to a branch's skeleton, and the branch's radius there.
std::pair<float, float> distance_to_skeleton(const Branch& branch, glm::vec3 p) {
    float best = std::numeric_limits<float>::max(), radius = 0.0f;
    for (std::size_t i = 0; i + 1 < branch.skeleton.size(); ++i) {
        const glm::vec3 a = branch.skeleton[i].position, b = branch.skeleton[i + 1].position;
        const float t = std::clamp(glm::dot(p - a, b - a) / glm::dot(b - a, b - a), 0.0f, 1.0f);
        const float d = glm::distance(p, a + t * (b - a));
        if (d < best) {
            best = d;
            radius = branch.skeleton[i].radius +
                     t * (branch.skeleton[i + 1].radius - branch.skeleton[i].radius);
        }
    }
    return {best, radius};
}

TEST(Binding, BranchCageMovesThatBranchAlone) {
    // The paper's local deformation: a cage around one limb and its twig; only they are bound.
    const TreeModel model = test::small_tree();
    const std::uint32_t limb = 1;
    Result<CageRig> rig = build_branch_cage_rig(model, limb, {});
    ASSERT_TRUE(rig) << rig.error().message;
    for (float seam_width : {0.0f, 2.0f}) {
        BindOptions options;
        options.seam_width = seam_width;
        Result<Binding> binding = build_binding(model.mesh, *rig, options);
        ASSERT_TRUE(binding) << binding.error().message;
        // Drag the tip end of the cage sideways: the limb bends, the tip more than the base.
        std::vector<float> controls(3 * binding->control_count(), 0.0f);
        for (std::uint32_t k = 4; k < 8; ++k)
            controls[3 * k + 2] = 0.4f;
        const std::vector<glm::vec3> moved = deform(*binding, controls);
        const glm::vec3 base = model.branches[limb].skeleton.front().position;
        const glm::vec3 tip = model.branches[limb].skeleton.back().position;
        float base_shift = 1e9f, tip_shift = 0.0f;
        for (std::size_t v = 0; v < moved.size(); ++v) {
            if (!in_subtree(model, model.mesh.branch_ids[v], limb)) {
                EXPECT_EQ(moved[v], model.mesh.positions[v]) << "vertex " << v;
                continue;
            }
            const float shift = glm::distance(moved[v], model.mesh.positions[v]);
            if (glm::distance(model.mesh.positions[v], base) < 0.1f)
                base_shift = std::min(base_shift, shift);
            if (glm::distance(model.mesh.positions[v], tip) < 0.1f)
                tip_shift = std::max(tip_shift, shift);
        }
        EXPECT_GT(tip_shift, 0.3f);
        EXPECT_LT(base_shift, 0.2f * tip_shift);
        // A uniform offset of the root cage moves the subtree rigidly (the twig's nested cage is
        // carried along with zero controls of its own), nothing else. With the collar, the part
        // of the limb inside the trunk stays where it is, and the rest beyond the collar moves
        // rigidly.
        std::vector<float> uniform(controls.size(), 0.0f);
        const glm::vec3 lift = {0.0f, 0.25f, 0.0f};
        offset_cage(*binding, 0, lift, uniform);
        const std::vector<glm::vec3> lifted = deform(*binding, uniform);
        for (std::size_t v = 0; v < lifted.size(); ++v) {
            const glm::vec3 p = model.mesh.positions[v];
            if (!in_subtree(model, model.mesh.branch_ids[v], limb)) {
                EXPECT_EQ(lifted[v], p) << "vertex " << v;
                continue;
            }
            const auto [distance, radius] = distance_to_skeleton(model.branches[0], p);
            if (seam_width == 0.0f || distance > (1.0f + seam_width) * radius) {
                EXPECT_LT(glm::distance(lifted[v], p + lift), 1e-6f) << "vertex " << v;
            } else if (distance <= radius) {
                EXPECT_EQ(lifted[v], p) << "vertex " << v << " inside the trunk";
            }
        }
    }
}

// The seam: how far a limb's base leaves the trunk surface it grows from, as the largest
// distance between where its vertices go and where the trunk's own deformation (the global cage
// alone, w = 1) takes the same points. Two sets of vertices: the junction (on or inside the
// trunk's surface) and the base (within two trunk radii of the trunk's surface).
struct SeamGap {
    float junction = 0.0f, base = 0.0f;
};
SeamGap seam_gap(const TreeModel& model, const Binding& binding,
                 const std::vector<glm::vec3>& trunk_field, std::span<const float> controls) {
    const std::vector<glm::vec3> moved = deform(binding, controls);
    SeamGap gap;
    for (std::size_t v = 0; v < moved.size(); ++v) {
        const Branch& branch = model.branches[model.mesh.branch_ids[v]];
        if (branch.order != 2) continue;
        const auto [distance, radius] =
            distance_to_skeleton(model.branches[0], model.mesh.positions[v]);
        const float g = glm::distance(moved[v], trunk_field[v]);
        if (distance <= radius) gap.junction = std::max(gap.junction, g);
        if (distance <= 3.0f * radius) gap.base = std::max(gap.base, g);
    }
    return gap;
}

// Trunk cage controls for a strong bend: every ring of the trunk cage pushed along +x by
// 0.3·h·t² (t: the ring's height fraction, h the tree height), the top one by 30% of the height.
// With one segment that is an affine shear of the box (which the carried cages reproduce
// exactly); `corner` pushes only one top corner instead, which is not affine.
std::vector<float> trunk_bend(const Binding& binding, float height, bool corner) {
    std::vector<float> controls(3 * binding.control_count(), 0.0f);
    const BoundCage& global = binding.cages()[0];
    const std::uint32_t rings = global.vertex_count / 4;
    for (std::uint32_t k = 0; k < global.vertex_count; ++k) {
        const float t = float(k / 4) / float(rings - 1);
        if (!corner || k == global.vertex_count - 4)
            controls[3 * (global.first_control + k)] = 0.3f * height * t * t;
    }
    return controls;
}

TEST(Binding, SeamStaysClosedUnderAStrongTrunkBend) {
    struct Case {
        const char* name;
        TreeModel model;
    };
    std::vector<Case> cases;
    cases.push_back({"small_tree", test::small_tree()});
    cases.push_back({"apple", apple(0.3f)});
    {
        Result<TreeParameters> birch = preset_parameters("birch");
        ASSERT_TRUE(birch);
        GenerateOptions options;
        options.detail = 0.3f;
        Result<TreeModel> tree = generate_tree(*birch, options);
        ASSERT_TRUE(tree) << tree.error().message;
        cases.push_back({"birch", std::move(*tree)});
    }
    for (const Case& c : cases) {
        const float height = tree_height(c.model);
        for (int segments : {1, 2, 4})
            for (bool corner : {false, true}) {
                if (corner && segments > 1) continue;
                Bound trunk_only = bind_tree(c.model, 2, segments, 1.0f, 0.0f);
                const std::vector<float> bend = trunk_bend(trunk_only.binding, height, corner);
                // Where the trunk's own deformation takes every point.
                const std::vector<glm::vec3> trunk_field = deform(trunk_only.binding, bend);
                float gap_at_zero = 0.0f;
                for (float w : {0.0f, 0.2f, 0.5f, 1.0f}) {
                    // The paper: equation (1) everywhere.
                    Bound paper = bind_tree(c.model, 2, segments, w, 0.0f);
                    const SeamGap gap = seam_gap(c.model, paper.binding, trunk_field, bend);
                    // The paper without carrying: the local cages stay where they were.
                    std::vector<float> positions(bend.size()), uncarried(bend.size());
                    cage_positions_from_controls(paper.binding, bend, positions);
                    const std::span<const float> rest = paper.binding.cage_rest_positions();
                    const std::size_t global_floats = 3 * paper.binding.cages()[0].vertex_count;
                    std::copy(rest.begin() + std::ptrdiff_t(global_floats), rest.end(),
                              positions.begin() + std::ptrdiff_t(global_floats));
                    controls_from_cage_positions(paper.binding, positions, uncarried);
                    const SeamGap loose = seam_gap(c.model, paper.binding, trunk_field, uncarried);
                    // With the seam collar (the default, 2 trunk radii).
                    Bound collar = bind_tree(c.model, 2, segments, w, 2.0f);
                    const SeamGap closed = seam_gap(c.model, collar.binding, trunk_field, bend);
                    std::printf(
                        "seam %-10s S=%d %s w=%.1f  junction/base gap, in h: carried %.5f/%.5f"
                        "  not carried %.5f/%.5f  collar %.5f/%.5f\n",
                        c.name, segments, corner ? "corner" : "bend  ", double(w),
                        double(gap.junction / height), double(gap.base / height),
                        double(loose.junction / height), double(loose.base / height),
                        double(closed.junction / height), double(closed.base / height));
                    if (w == 0.0f) gap_at_zero = gap.base;
                    // x_w − x_1 = (1 − w)(x_0 − x_1): the gap shrinks linearly to 0 at w = 1.
                    EXPECT_NEAR(gap.base, (1.0f - w) * gap_at_zero, 1e-5f * height) << c.name;
                    // Carrying is what keeps the limb on the trunk at all.
                    if (w < 1.0f && !corner) {
                        EXPECT_LT(gap.base, 0.2f * loose.base) << c.name;
                    }
                    // A one-segment bend is a shear: carried cages follow it exactly.
                    if (segments == 1 && !corner) {
                        EXPECT_LT(gap.base, 1e-5f * height) << c.name;
                    }
                    // The collar closes the junction whatever the edit and w.
                    EXPECT_LT(closed.junction, 1e-5f * height) << c.name;
                    EXPECT_LE(closed.base, gap.base + 1e-5f * height) << c.name;
                }
            }
    }
}

TEST(Binding, BadInputsAreErrors) {
    const TreeModel model = test::small_tree();
    Result<CageRig> rig = build_cage_rig(model, {});
    ASSERT_TRUE(rig);
    auto message = [](const Mesh& mesh, const CageRig& r, float w) {
        BindOptions options;
        options.global_weight = w;
        Result<Binding> binding = build_binding(mesh, r, options);
        return binding ? std::string("no error") : binding.error().message;
    };
    EXPECT_NE(message(model.mesh, *rig, 1.5f).find("w = 1.5"), std::string::npos);
    EXPECT_NE(message(model.mesh, *rig, -0.1f).find("outside [0, 1]"), std::string::npos);
    EXPECT_NE(message(model.mesh, *rig, std::numeric_limits<float>::quiet_NaN()).find("w = "),
              std::string::npos);

    for (float seam_width : {-1.0f, 11.0f, std::numeric_limits<float>::infinity()}) {
        BindOptions options;
        options.seam_width = seam_width;
        Result<Binding> binding = build_binding(model.mesh, *rig, options);
        ASSERT_FALSE(binding);
        EXPECT_NE(binding.error().message.find("seam width"), std::string::npos);
    }

    Mesh nan_mesh = model.mesh;
    nan_mesh.positions[7].z = std::numeric_limits<float>::quiet_NaN();
    EXPECT_NE(message(nan_mesh, *rig, 0.2f).find("vertex 7"), std::string::npos);

    CageRig flipped = *rig;
    std::swap(flipped.cages[1].triangles[0], flipped.cages[1].triangles[1]);
    const std::string flipped_message = message(model.mesh, flipped, 0.2f);
    EXPECT_NE(flipped_message.find("cage 1"), std::string::npos) << flipped_message;

    CageRig flat = *rig;
    for (std::size_t i = 3 * flat.cages[2].first_vertex; i < 3 * (flat.cages[2].first_vertex + 8);
         i += 3)
        flat.rest_vertices[i + 1] = 2.0f;  // every vertex of cage 2 at one height
    EXPECT_NE(message(model.mesh, flat, 0.2f).find("cage 2"), std::string::npos);

    CageRig misordered = *rig;
    misordered.cages[1].parent = 2;
    EXPECT_NE(message(model.mesh, misordered, 0.2f).find("parent cage 2"), std::string::npos);

    CageRig short_rig = *rig;
    short_rig.branch_cage.resize(2);
    EXPECT_NE(message(model.mesh, short_rig, 0.2f).find("the rig knows 2 branches"),
              std::string::npos);
}

}  // namespace
}  // namespace treecage
