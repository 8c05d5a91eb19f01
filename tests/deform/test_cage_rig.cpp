// Cages from the branch hierarchy: oriented boxes that follow the tree, hold their vertices
// strictly inside, nest by branch order, and pass the MVC cage check.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <utility>

#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/mat3x3.hpp>

#include "test_support.hpp"
#include "treecage/deform/cage.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/mean_value_coordinates.hpp"
#include "treecage/engine/generator.hpp"

namespace treecage {
namespace {

// Rotates every position, normal and skeleton point of a tree about the origin.
TreeModel rotated(TreeModel model, const glm::mat3& rotation) {
    for (glm::vec3& p : model.mesh.positions)
        p = rotation * p;
    for (glm::vec3& n : model.mesh.normals)
        n = rotation * n;
    for (Branch& b : model.branches)
        for (SkeletonPoint& s : b.skeleton)
            s.position = rotation * s.position;
    return model;
}

glm::mat3 some_rotation() {
    return glm::mat3(glm::rotate(glm::mat4(1.0f), 0.7f, glm::normalize(glm::vec3(1, 2, 3))));
}

// small_tree() with an elliptic trunk (x stretched), so the trunk's cross-section has a
// principal direction, and a leaf card on the twig.
TreeModel elliptic_tree_with_leaf() {
    TreeModel model = test::small_tree();
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        if (model.mesh.branch_ids[v] == 0) model.mesh.positions[v].x *= 1.8f;
    const std::uint32_t twig = 3;
    const glm::vec3 at = {0.75f, 2.4f, 0.3f};
    const auto first = static_cast<std::uint32_t>(model.mesh.vertex_count());
    for (glm::vec3 corner : {glm::vec3(0, 0, 0), glm::vec3(0.08f, 0.02f, 0),
                             glm::vec3(0.08f, 0.06f, 0.05f), glm::vec3(0, 0.04f, 0.05f)}) {
        model.mesh.positions.push_back(at + corner);
        model.mesh.normals.push_back({0, 0, 1});
        model.mesh.uvs.push_back({0, 0});
        model.mesh.branch_ids.push_back(twig);
        model.mesh.materials.push_back(Material::leaf);
    }
    model.mesh.indices.insert(model.mesh.indices.end(),
                              {first, first + 1, first + 2, first, first + 2, first + 3});
    compute_vertex_normals(model.mesh);
    return model;
}

std::vector<glm::vec3> cage_points(const CageRig& rig, std::size_t c) {
    const std::span<const float> v = rig.cage_vertices(c);
    std::vector<glm::vec3> points;
    for (std::size_t i = 0; i < v.size(); i += 3)
        points.push_back({v[i], v[i + 1], v[i + 2]});
    return points;
}

// Signed distance of p to the plane of each triangle, outward positive; the largest one.
// Negative means p is inside every face plane of a convex cage.
float largest_face_distance(const CageRig& rig, std::size_t c, glm::vec3 p) {
    const std::vector<glm::vec3> v = cage_points(rig, c);
    const std::vector<std::uint32_t>& t = rig.cages[c].triangles;
    float largest = std::numeric_limits<float>::lowest();
    for (std::size_t i = 0; i < t.size(); i += 3) {
        const glm::vec3 n =
            glm::normalize(glm::cross(v[t[i + 1]] - v[t[i]], v[t[i + 2]] - v[t[i]]));
        largest = std::max(largest, glm::dot(p - v[t[i]], n));
    }
    return largest;
}

// Volume enclosed by a closed triangle mesh (divergence theorem), positive when outward.
double enclosed_volume(const std::vector<glm::vec3>& v, const std::vector<std::uint32_t>& t) {
    double volume = 0.0;
    for (std::size_t i = 0; i < t.size(); i += 3)
        volume += glm::dot(glm::dvec3(v[t[i]]),
                           glm::cross(glm::dvec3(v[t[i + 1]]), glm::dvec3(v[t[i + 2]]))) /
                  6.0;
    return volume;
}

float longest_extent(const OrientedBox& box) {
    const glm::vec3 e = box.extent();
    return std::max({e.x, e.y, e.z});
}

TEST(CageRig, GlobalCageIsTheTrunksBoxAlongItsSkeleton) {
    const TreeModel model = test::small_tree();
    Result<CageRig> rig = build_cage_rig(model, {});
    ASSERT_TRUE(rig) << rig.error().message;
    const Cage& global = rig->cages[0];
    EXPECT_EQ(global.level, 0);
    EXPECT_EQ(global.branch, 0u);
    EXPECT_EQ(global.parent, Cage::no_parent);
    // The trunk runs (0,0,0) → (0,3,0).
    EXPECT_NEAR(glm::dot(global.box.axes[2], glm::vec3(0, 1, 0)), 1.0f, 1e-6f);
    // A right-handed orthonormal frame.
    for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(glm::length(global.box.axes[i]), 1.0f, 1e-6f);
    EXPECT_NEAR(glm::dot(glm::cross(global.box.axes[0], global.box.axes[1]), global.box.axes[2]),
                1.0f, 1e-6f);
    // The trunk's box only (radius 0.2, height 3): the limbs stick out of it.
    EXPECT_LT(global.box.extent().x, 0.8f);
    EXPECT_LT(global.box.extent().y, 0.8f);
    EXPECT_NEAR(global.box.extent().z, 3.0f * 1.1f, 1e-4f);
}

TEST(CageRig, CagesTurnWithTheTreeAndKeepTheirVolume) {
    const glm::mat3 rotation = some_rotation();
    for (const TreeModel& model : {test::small_tree(), elliptic_tree_with_leaf()}) {
        for (int depth : {2, 3}) {
            CageRigOptions options;
            options.depth = depth;
            Result<CageRig> rig = build_cage_rig(model, options);
            Result<CageRig> turned = build_cage_rig(rotated(model, rotation), options);
            ASSERT_TRUE(rig) << rig.error().message;
            ASSERT_TRUE(turned) << turned.error().message;
            ASSERT_EQ(rig->cages.size(), turned->cages.size());
            for (std::size_t c = 0; c < rig->cages.size(); ++c) {
                const OrientedBox& a = rig->cages[c].box;
                const OrientedBox& b = turned->cages[c].box;
                EXPECT_EQ(rig->cages[c].branch, turned->cages[c].branch);
                EXPECT_LT(glm::distance(rotation * a.axes[2], b.axes[2]), 1e-5f) << "cage " << c;
                EXPECT_NEAR(b.volume(), a.volume(), 1e-4f * a.volume()) << "cage " << c;
                // A rotated box is not world-aligned any more.
                EXPECT_LT(std::abs(b.axes[2].y), 0.999f);
            }
        }
    }
    // Where the cross-section has a principal direction (the elliptic trunk, and the limb that
    // carries the twig), the whole box turns: its corners are the rotated corners.
    const TreeModel model = elliptic_tree_with_leaf();
    Result<CageRig> rig = build_cage_rig(model, {});
    Result<CageRig> turned = build_cage_rig(rotated(model, rotation), {});
    ASSERT_TRUE(rig && turned);
    for (std::size_t c : {std::size_t{0}, std::size_t{1}}) {
        ASSERT_EQ(rig->cages[c].branch, c);
        const std::vector<glm::vec3> a = cage_points(*rig, c);
        const std::vector<glm::vec3> b = cage_points(*turned, c);
        for (const glm::vec3& p : a) {
            float nearest = std::numeric_limits<float>::max();
            for (const glm::vec3& q : b)
                nearest = std::min(nearest, glm::distance(rotation * p, q));
            EXPECT_LT(nearest, 1e-5f * longest_extent(rig->cages[c].box)) << "cage " << c;
        }
    }
}

TEST(CageRig, EveryBoundVertexIsStrictlyInsideEachOfItsCages) {
    const TreeModel model = elliptic_tree_with_leaf();
    for (int depth : {1, 2, 3})
        for (int segments : {1, 2, 4}) {
            CageRigOptions options;
            options.depth = depth;
            options.segments = segments;
            Result<CageRig> rig = build_cage_rig(model, options);
            ASSERT_TRUE(rig) << rig.error().message;
            for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
                const std::int32_t own = rig->branch_cage[model.mesh.branch_ids[v]];
                ASSERT_GE(own, 0);
                // Its own cage and every ancestor; the root is the trunk's own box, so it holds
                // the trunk's vertices only (the others get exterior coordinates).
                for (std::int32_t c = own; c >= 0; c = rig->cages[c].parent) {
                    if (c == 0 && model.mesh.branch_ids[v] != 0) continue;
                    const OrientedBox& box = rig->cages[c].box;
                    // The margin is relative to the unpadded box's longest extent.
                    const float pad =
                        options.margin * longest_extent(box) / (1.0f + 2.0f * options.margin);
                    EXPECT_LT(largest_face_distance(*rig, std::size_t(c), model.mesh.positions[v]),
                              -0.99f * pad)
                        << "vertex " << v << ", cage " << c << ", depth " << depth << ", segments "
                        << segments;
                }
            }
        }
}

TEST(CageRig, BoxCagesOfAnySegmentCountAreClosedOutwardBoxes) {
    OrientedBox box;
    box.origin = {0.3f, -0.2f, 1.0f};
    const glm::mat3 r = some_rotation();
    for (int i = 0; i < 3; ++i)
        box.axes[i] = r[i];
    box.lower = {-0.4f, -0.1f, -0.2f};
    box.upper = {0.5f, 0.3f, 2.1f};
    for (int segments = 1; segments <= 6; ++segments) {
        std::vector<float> vertices(3 * box_cage_vertex_count(segments));
        std::vector<std::uint32_t> triangles(3 * box_cage_triangle_count(segments));
        box_cage_mesh(box, segments, vertices, triangles);
        EXPECT_EQ(vertices.size(), 3u * 4u * std::size_t(segments + 1));
        EXPECT_EQ(triangles.size(), 3u * (8u * std::size_t(segments) + 4u));
        const Status valid = validate_cage(vertices, triangles, "box");
        EXPECT_TRUE(valid) << (valid ? "" : valid.error().message);

        // Every directed edge once, its reverse once: closed and consistently oriented.
        std::map<std::pair<std::uint32_t, std::uint32_t>, int> edges;
        for (std::size_t t = 0; t < triangles.size(); t += 3)
            for (int j = 0; j < 3; ++j)
                ++edges[{triangles[t + j], triangles[t + (j + 1) % 3]}];
        for (const auto& [edge, count] : edges) {
            EXPECT_EQ(count, 1);
            EXPECT_EQ(edges.count({edge.second, edge.first}), 1u);
        }
        std::vector<glm::vec3> points;
        for (std::size_t i = 0; i < vertices.size(); i += 3)
            points.push_back({vertices[i], vertices[i + 1], vertices[i + 2]});
        EXPECT_NEAR(enclosed_volume(points, triangles), box.volume(), 1e-5 * box.volume());
        // Ring k sits at its fraction of the axis, at the box's corners.
        for (std::size_t i = 0; i < points.size(); ++i) {
            const glm::vec3 c = box.to_frame(points[i]);
            const float z =
                box.lower.z + (box.upper.z - box.lower.z) * float(i / 4) / float(segments);
            EXPECT_NEAR(c.z, z, 1e-5f);
            EXPECT_TRUE(std::abs(c.x - box.lower.x) < 1e-5f || std::abs(c.x - box.upper.x) < 1e-5f);
            EXPECT_TRUE(std::abs(c.y - box.lower.y) < 1e-5f || std::abs(c.y - box.upper.y) < 1e-5f);
        }
    }
}

TEST(CageRig, CagesNestByBranchOrderAndShareOneFlatLayout) {
    const TreeModel model = elliptic_tree_with_leaf();
    for (int depth : {1, 2, 3, 4}) {
        CageRigOptions options;
        options.depth = depth;
        options.segments = 2;
        Result<CageRig> rig = build_cage_rig(model, options);
        ASSERT_TRUE(rig) << rig.error().message;
        // One cage per branch of order ≤ depth (all have vertices here).
        std::size_t expected = 0;
        for (const Branch& b : model.branches)
            expected += b.order <= depth ? 1 : 0;
        EXPECT_EQ(rig->cages.size(), expected);
        std::uint32_t next = 0;
        for (std::size_t c = 0; c < rig->cages.size(); ++c) {
            const Cage& cage = rig->cages[c];
            const Branch& branch = model.branches[cage.branch];
            EXPECT_EQ(cage.level, branch.order - 1);
            EXPECT_EQ(cage.first_vertex, next);
            EXPECT_EQ(cage.vertex_count, 12u);
            EXPECT_EQ(rig->vertex_index(c, 5), next + 5);
            next += cage.vertex_count;
            if (c == 0) {
                EXPECT_EQ(cage.parent, Cage::no_parent);
                EXPECT_TRUE(cage.junction.empty());  // the trunk grows out of nothing
                continue;
            }
            ASSERT_GE(cage.parent, 0);
            ASSERT_LT(cage.parent, std::int32_t(c));
            // Carried by the cage of its parent branch.
            EXPECT_EQ(rig->cages[cage.parent].branch, std::uint32_t(branch.parent));
            EXPECT_EQ(rig->cages[cage.parent].level, cage.level - 1);
            // Its junction: points of the parent's skeleton, around where the branch grows out.
            ASSERT_FALSE(cage.junction.empty());
            const std::vector<SkeletonPoint>& parent_skeleton =
                model.branches[branch.parent].skeleton;
            const SkeletonPoint at = skeleton_point_at(parent_skeleton, branch.attach_parameter);
            float nearest = std::numeric_limits<float>::max();
            for (const SkeletonPoint& q : cage.junction) {
                EXPECT_TRUE(std::any_of(parent_skeleton.begin(), parent_skeleton.end(),
                                        [&](const SkeletonPoint& s) {
                                            return s.position == q.position && s.radius == q.radius;
                                        }));
                nearest = std::min(nearest, glm::distance(q.position, at.position));
            }
            EXPECT_LE(nearest, skeleton_length(parent_skeleton));
        }
        EXPECT_EQ(rig->vertex_count(), next);
        // Each branch is bound to the cage of its deepest caged ancestor-or-self.
        for (std::uint32_t b = 0; b < model.branches.size(); ++b) {
            std::uint32_t caged = b;
            while (model.branches[caged].order > depth)
                caged = std::uint32_t(model.branches[caged].parent);
            ASSERT_GE(rig->branch_cage[b], 0);
            EXPECT_EQ(rig->cages[rig->branch_cage[b]].branch, caged) << "branch " << b;
        }
        for (std::size_t c = 0; c < rig->cages.size(); ++c) {
            const Status valid = validate_cage(rig->cage_vertices(c), rig->cages[c].triangles,
                                               "cage " + std::to_string(c));
            EXPECT_TRUE(valid) << (valid ? "" : valid.error().message);
        }
    }
}

TEST(CageRig, BranchRigBindsTheSelectedSubtreeAlone) {
    const TreeModel model = elliptic_tree_with_leaf();
    const std::uint32_t limb = 1;  // carries the twig (branch 3) and its leaf
    for (int depth : {1, 2}) {
        CageRigOptions options;
        options.depth = depth;
        Result<CageRig> rig = build_branch_cage_rig(model, limb, options);
        ASSERT_TRUE(rig) << rig.error().message;
        ASSERT_EQ(rig->cages.size(), std::size_t(depth));
        EXPECT_EQ(rig->cages[0].branch, limb);
        EXPECT_EQ(rig->cages[0].level, 0);
        EXPECT_FALSE(rig->cages[0].junction.empty());  // it grows out of the (unbound) trunk
        EXPECT_EQ(rig->branch_cage[0], CageRig::no_cage);
        EXPECT_EQ(rig->branch_cage[2], CageRig::no_cage);
        EXPECT_EQ(rig->branch_cage[1], 0);
        EXPECT_EQ(rig->branch_cage[3], depth == 1 ? 0 : 1);
        const glm::vec3 limb_axis = glm::normalize(model.branches[limb].skeleton.back().position -
                                                   model.branches[limb].skeleton.front().position);
        EXPECT_NEAR(glm::dot(rig->cages[0].box.axes[2], limb_axis), 1.0f, 1e-6f);
        // The root cage holds the limb, the twig and the leaf.
        for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
            if (model.mesh.branch_ids[v] == 1 || model.mesh.branch_ids[v] == 3) {
                EXPECT_LT(largest_face_distance(*rig, 0, model.mesh.positions[v]), 0.0f);
            }
    }
}

TEST(CageRig, BadOptionsAndTreesAreErrors) {
    const TreeModel model = test::small_tree();
    auto message = [&](const TreeModel& m, CageRigOptions o) {
        Result<CageRig> rig = build_cage_rig(m, o);
        return rig ? std::string("no error") : rig.error().message;
    };
    CageRigOptions options;
    options.depth = 0;
    EXPECT_NE(message(model, options).find("depth 0"), std::string::npos);
    options = {};
    options.segments = 0;
    EXPECT_NE(message(model, options).find("segments 0"), std::string::npos);
    options = {};
    options.margin = 0.0f;
    EXPECT_NE(message(model, options).find("margin"), std::string::npos);
    options.margin = std::numeric_limits<float>::quiet_NaN();
    EXPECT_NE(message(model, options).find("margin"), std::string::npos);

    TreeModel no_trunk_axis = model;
    no_trunk_axis.branches[0].skeleton[1].position = no_trunk_axis.branches[0].skeleton[0].position;
    EXPECT_NE(message(no_trunk_axis, {}).find("zero length"), std::string::npos)
        << message(no_trunk_axis, {});
    TreeModel broken = model;
    broken.mesh.positions[4].y = std::numeric_limits<float>::quiet_NaN();
    EXPECT_NE(message(broken, {}).find("vertex 4"), std::string::npos) << message(broken, {});

    Result<CageRig> missing = build_branch_cage_rig(model, 7, {});
    ASSERT_FALSE(missing);
    EXPECT_NE(missing.error().message.find("branch 7"), std::string::npos);
}

}  // namespace
}  // namespace treecage
