// The viewer's playable tree without GL: dragged cage vertices move exactly as far as dragged,
// edits survive the EDITS.json round trip, live wind changes keep the springs' state, and going
// back in time replays the same frame.

#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/viewer/animated_tree.hpp"
#include "treecage/viewer/overlays.hpp"

namespace treecage {
namespace {

glm::vec3 cage_vertex(const AnimatedTree& tree, std::uint32_t cage, std::uint32_t k) {
    const std::size_t i = tree.timeline().rig().vertex_index(cage, k);
    const std::span<const float> p = tree.cage_positions();
    return {p[3 * i], p[3 * i + 1], p[3 * i + 2]};
}

AnimatedTree calm_tree() {
    TimelineSettings settings;
    settings.wind = WindSettings::calm();
    Result<AnimatedTree> tree = AnimatedTree::create(test::small_tree(), settings);
    EXPECT_TRUE(tree.ok()) << (tree ? "" : tree.error().message);
    return std::move(tree).value();
}

TEST(AnimatedTree, DraggedRootVertexMovesByTheDrag) {
    AnimatedTree tree = calm_tree();
    ASSERT_TRUE(tree.advance_to(0.5).ok());
    const std::vector<std::uint32_t> top = cage_ring_vertices(tree.timeline().rig(), 0, 1);
    ASSERT_FALSE(top.empty());
    const glm::vec3 before = cage_vertex(tree, 0, top[0]);
    const glm::vec3 other_before = cage_vertex(tree, 0, 0);
    // Two drags of the same ring merge into one edit of their sum.
    ASSERT_TRUE(tree.drag(0, top, glm::vec3(0.3f, 0.0f, 0.0f)).ok());
    ASSERT_TRUE(tree.drag(0, top, glm::vec3(0.1f, 0.05f, 0.0f)).ok());
    ASSERT_EQ(tree.edits().size(), 1u);
    const glm::vec3 after = cage_vertex(tree, 0, top[0]);
    EXPECT_NEAR(after.x - before.x, 0.4f, 1e-5f);
    EXPECT_NEAR(after.y - before.y, 0.05f, 1e-5f);
    EXPECT_NEAR(after.z - before.z, 0.0f, 1e-5f);
    if (std::find(top.begin(), top.end(), 0u) == top.end()) {
        EXPECT_NEAR(glm::length(cage_vertex(tree, 0, 0) - other_before), 0.0f, 1e-6f);
    }
    // The mesh follows: the trunk's top moves toward +x, its base ring stays.
    const std::span<const float> moved = tree.cpu_positions();
    const TreeModel& model = tree.model();
    float top_shift = 0.0f;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        if (model.mesh.branch_ids[v] == 0)
            top_shift = std::max(top_shift, moved[3 * v] - model.mesh.positions[v].x);
    EXPECT_GT(top_shift, 0.1f);
    // A different selection is a new edit; errors change nothing.
    ASSERT_TRUE(tree.drag(0, std::vector<std::uint32_t>{0}, glm::vec3(0.0f, 0.0f, 0.1f)).ok());
    EXPECT_EQ(tree.edits().size(), 2u);
    EXPECT_FALSE(tree.drag(99, top, glm::vec3(1.0f)).ok());
    EXPECT_FALSE(tree.drag(0, std::vector<std::uint32_t>{9999}, glm::vec3(1.0f)).ok());
    EXPECT_EQ(tree.edits().size(), 2u);
}

TEST(AnimatedTree, EditsRoundTripThroughJson) {
    AnimatedTree tree = calm_tree();
    const std::vector<std::uint32_t> top = cage_ring_vertices(tree.timeline().rig(), 0, 1);
    ASSERT_TRUE(tree.drag(0, top, glm::vec3(0.2f, -0.1f, 0.3f)).ok());
    ASSERT_TRUE(tree.advance_to(0.25).ok());
    const std::vector<float> edited(tree.cage_positions().begin(), tree.cage_positions().end());
    const std::string json = cage_edits_json(tree.edits());
    Result<std::vector<CageEdit>> parsed =
        parse_cage_edits(json, "edits.json", tree.timeline().rig(), tree.model());
    ASSERT_TRUE(parsed.ok()) << parsed.error().message;
    ASSERT_TRUE(tree.set_edits({}).ok());
    EXPECT_NE(std::vector<float>(tree.cage_positions().begin(), tree.cage_positions().end()),
              edited);
    ASSERT_TRUE(tree.set_edits(std::move(parsed).value()).ok());
    const std::span<const float> back = tree.cage_positions();
    for (std::size_t i = 0; i < edited.size(); ++i)
        EXPECT_NEAR(back[i], edited[i], 1e-6f) << i;
}

TEST(AnimatedTree, ChangingTheWindKeepsTheRunningState) {
    TimelineSettings settings;
    settings.wind = WindSettings::strong();
    Result<AnimatedTree> tree = AnimatedTree::create(test::small_tree(), settings);
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    ASSERT_TRUE(tree->advance_to(2.0).ok());
    const std::vector<float> at_two(tree->controls().begin(), tree->controls().end());
    // Calm from now on: the state at t = 2 is where it was (no jump), and the tree then swings
    // back toward rest instead of carrying on in the strong wind.
    ASSERT_TRUE(tree->set_wind(WindSettings::calm()).ok());
    EXPECT_EQ(tree->time(), 2.0);
    EXPECT_EQ(std::vector<float>(tree->controls().begin(), tree->controls().end()), at_two);
    EXPECT_FALSE(tree->set_wind([] {
                         WindSettings bad;
                         bad.mean_speed = -1.0f;
                         return bad;
                     }())
                     .ok());
    // Going back replays from rest: the frame at 1 s is the same either way.
    ASSERT_TRUE(tree->set_wind(WindSettings::strong()).ok());
    ASSERT_TRUE(tree->advance_to(1.0).ok());
    const std::vector<float> replayed(tree->controls().begin(), tree->controls().end());
    Result<AnimatedTree> fresh = AnimatedTree::create(test::small_tree(), settings);
    ASSERT_TRUE(fresh.ok());
    ASSERT_TRUE(fresh->advance_to(1.0).ok());
    EXPECT_EQ(replayed, std::vector<float>(fresh->controls().begin(), fresh->controls().end()));
    double energy = 0.0;
    for (float c : replayed)
        energy += static_cast<double>(c) * c;
    EXPECT_GT(energy, 0.0);  // the strong wind did move it
    EXPECT_FALSE(tree->advance_to(std::nan("")).ok());
    EXPECT_FALSE(tree->set_global_weight(1.5f).ok());
}

TimelineSettings growth_settings() {
    TimelineSettings settings;
    settings.kind = ClipKind::growth;
    settings.wind = WindSettings::calm();
    settings.growth.growth_seconds = 4.0f;
    settings.growth.sag = false;  // calm and no sag: the springs stay at rest
    return settings;
}

float largest_difference(std::span<const float> a, std::span<const float> b) {
    float largest = 0.0f;
    for (std::size_t i = 0; i < a.size(); ++i)
        largest = std::max(largest, std::abs(a[i] - b[i]));
    return largest;
}

TEST(AnimatedTree, EditsApplyToGrowthPlayback) {
    const TimelineSettings settings = growth_settings();
    Result<AnimatedTree> edited = AnimatedTree::create(test::small_tree(), settings);
    Result<AnimatedTree> plain = AnimatedTree::create(test::small_tree(), settings);
    ASSERT_TRUE(edited.ok()) << edited.error().message;
    ASSERT_TRUE(plain.ok());
    ASSERT_FALSE(edited->gpu_deformable());
    // Loaded as an EDITS.json would be: the trunk's top ring 0.3 m along +x.
    Result<std::vector<CageEdit>> edits =
        parse_cage_edits(R"({"edits": [{"cage": 0, "ring": "top", "offset": [0.3, 0.0, 0.0]}]})",
                         "edits.json", edited->timeline().rig(), edited->model());
    ASSERT_TRUE(edits.ok()) << edits.error().message;
    ASSERT_TRUE(edited->set_edits(std::move(edits).value()).ok());

    // Full grown, the growth clip shows exactly what a wind clip of the same rig (depth = the
    // tree's highest order) shows with the same edits in calm air: the growth maps are the
    // identity by then, and the edits went through the same deformer.
    const double full = settings.growth.growth_seconds + 0.5;
    ASSERT_TRUE(edited->advance_to(full).ok());
    int depth = 0;
    for (const Cage& cage : edited->timeline().rig().cages)
        depth = std::max(depth, cage.level + 1);
    TimelineSettings wind = settings;
    wind.kind = ClipKind::wind;
    wind.rig.depth = depth;
    Result<AnimatedTree> reference = AnimatedTree::create(test::small_tree(), wind);
    ASSERT_TRUE(reference.ok()) << reference.error().message;
    ASSERT_EQ(reference->timeline().rig().vertex_count(), edited->timeline().rig().vertex_count());
    ASSERT_TRUE(reference->set_edits(edited->edits()).ok());
    ASSERT_TRUE(reference->advance_to(full).ok());
    const float height = edited->height();
    EXPECT_LT(largest_difference(edited->cpu_positions(), reference->cpu_positions()),
              1e-5f * height);
    EXPECT_LT(largest_difference(edited->cage_positions(), reference->cage_positions()),
              1e-5f * height);
    // The edited top ring is 0.3 m along +x of where it is without the edit.
    ASSERT_TRUE(plain->advance_to(full).ok());
    const std::vector<std::uint32_t> top = cage_ring_vertices(edited->timeline().rig(), 0, 1);
    for (std::uint32_t k : top) {
        const glm::vec3 moved = cage_vertex(*edited, 0, k) - cage_vertex(*plain, 0, k);
        EXPECT_NEAR(moved.x, 0.3f, 1e-5f);
        EXPECT_NEAR(moved.y, 0.0f, 1e-5f);
        EXPECT_NEAR(moved.z, 0.0f, 1e-5f);
    }

    // Half way through the growth the edit shows too, carried by the growing trunk: the trunk
    // leans toward +x, less than full grown (it is shorter), and its normals stay unit.
    const double half = 0.5 * settings.growth.growth_seconds;
    ASSERT_TRUE(edited->advance_to(half).ok());  // back in time: re-simulated from rest
    ASSERT_TRUE(plain->advance_to(half).ok());
    const TreeModel& model = edited->model();
    const std::span<const float> a = edited->cpu_positions();
    const std::span<const float> b = plain->cpu_positions();
    double shift = 0.0, full_shift = 0.0;
    std::size_t trunk = 0;
    const std::vector<float> full_edited(reference->cpu_positions().begin(),
                                         reference->cpu_positions().end());
    Result<AnimatedTree> full_plain = AnimatedTree::create(test::small_tree(), wind);
    ASSERT_TRUE(full_plain.ok());
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        if (model.mesh.branch_ids[v] == 0) {
            shift += a[3 * v] - b[3 * v];
            full_shift += full_edited[3 * v] - full_plain->cpu_positions()[3 * v];
            ++trunk;
        }
    ASSERT_GT(trunk, 0u);
    shift /= static_cast<double>(trunk);
    full_shift /= static_cast<double>(trunk);
    EXPECT_GT(shift, 0.02);
    EXPECT_LT(shift, full_shift);
    const std::span<const float> normals = edited->cpu_normals();
    ASSERT_EQ(normals.size(), a.size());
    for (std::size_t v = 0; v < model.mesh.vertex_count(); v += 7) {
        const float length =
            glm::length(glm::vec3(normals[3 * v], normals[3 * v + 1], normals[3 * v + 2]));
        if (length > 0.0f) {
            EXPECT_NEAR(length, 1.0f, 1e-4f) << v;
        }
    }
}

TEST(AnimatedTree, DraggingAGrowingCageMovesItAsShown) {
    Result<AnimatedTree> tree = AnimatedTree::create(test::small_tree(), growth_settings());
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    ASSERT_TRUE(tree->advance_to(2.0).ok());  // half grown: the maps scale the cages down
    const std::vector<std::uint32_t> top = cage_ring_vertices(tree->timeline().rig(), 0, 1);
    const auto centroid = [&] {
        glm::vec3 sum(0.0f);
        for (std::uint32_t v : top)
            sum += cage_vertex(*tree, 0, v);
        return sum / static_cast<float>(top.size());
    };
    const glm::vec3 before = centroid();
    const glm::vec3 delta(0.1f, 0.0f, 0.05f);
    ASSERT_TRUE(tree->drag(0, top, delta).ok());
    // The shown vertices follow the drag although the growth map moves with the cage (with
    // A⁻¹·delta alone they were off by 9 %).
    const glm::vec3 moved = centroid() - before;
    EXPECT_LE(glm::length(moved - delta), 2e-4f * glm::length(delta))
        << moved.x << " " << moved.y << " " << moved.z;
    // The edit is in the full-grown frame: larger than the drag while the tree is small.
    ASSERT_EQ(tree->edits().size(), 1u);
    EXPECT_GT(glm::length(tree->edits()[0].value), glm::length(delta));
    // A second drag of the same vertices merges into that edit and moves them on as shown.
    const glm::vec3 second(-0.02f, 0.03f, 0.0f);
    ASSERT_TRUE(tree->drag(0, top, second).ok());
    EXPECT_EQ(tree->edits().size(), 1u);
    EXPECT_LE(glm::length(centroid() - before - delta - second),
              2e-4f * glm::length(delta + second));
}

TEST(CageWireframe, DrawsTheBoxEdgesWithoutQuadDiagonals) {
    for (int segments : {1, 3}) {
        Result<CageRig> rig = build_cage_rig(test::small_tree(), {2, segments, 0.05f});
        ASSERT_TRUE(rig.ok()) << rig.error().message;
        const CageWireframe wireframe(*rig);
        std::vector<glm::vec3> positions, colours;
        wireframe.append_lines(rig->rest_vertices, 0, positions, colours);
        // A box of S segments: 4 edges around each of its S + 1 rings, 4 along each segment.
        EXPECT_EQ(positions.size(), 2u * 4u * static_cast<std::size_t>(2 * segments + 1));
        EXPECT_EQ(colours.size(), positions.size());
        for (const glm::vec3& colour : colours)
            EXPECT_EQ(colour, cage_level_colour(0));
        // Every cage's edges at all levels: one box's worth per cage.
        positions.clear();
        colours.clear();
        wireframe.append_lines(rig->rest_vertices, 16, positions, colours);
        EXPECT_EQ(positions.size(), rig->cages.size() * 2u * 4u * (2u * segments + 1u));
    }
}

}  // namespace
}  // namespace treecage
