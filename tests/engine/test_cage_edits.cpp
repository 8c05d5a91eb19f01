#include <cmath>

#include <gtest/gtest.h>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_carrier.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/engine/cage_edits.hpp"

namespace treecage {
namespace {

struct Rigged {
    TreeModel model = test::small_tree();
    CageRig rig;
    Binding binding;
};

Rigged rig_small_tree(int segments = 1) {
    TreeModel model = test::small_tree();
    CageRigOptions options;
    options.segments = segments;
    CageRig rig = build_cage_rig(model, options).value();
    Binding binding = build_binding(model.mesh, rig, BindOptions{}).value();
    return Rigged{std::move(model), std::move(rig), std::move(binding)};
}

std::string error_of(const Rigged& r, const std::string& json) {
    Result<std::vector<CageEdit>> edits = parse_cage_edits(json, "edits.json", r.rig, r.model);
    return edits ? std::string("(no error)") : edits.error().message;
}

void expect_error(const Rigged& r, const std::string& json, const std::string& fragment) {
    const std::string message = error_of(r, json);
    EXPECT_NE(message.find("edits.json"), std::string::npos) << message;
    EXPECT_NE(message.find(fragment), std::string::npos) << message;
}

TEST(CageEdits, BadInputSaysWhatAndWhere) {
    const Rigged r = rig_small_tree();
    expect_error(r, "{\"edits\": [", "not valid JSON at byte");
    expect_error(r, "[]", "\"edits\" array");
    expect_error(r, R"({"edits": [{"cage": 99, "vertex": 0, "offset": [1,0,0]}]})",
                 "edit 0: cage 99 does not exist");
    expect_error(r, R"({"edits": [{"cage": 0, "vertex": 8, "offset": [1,0,0]}]})",
                 "vertex 8 does not exist");
    expect_error(r, R"({"edits": [{"cage": 0, "vertex": 1, "offset": [1,0,0]},
                                  {"cage": "oak", "vertex": 0, "offset": [1,0,0]}]})",
                 "edit 1: no cage is built around a branch named 'oak'");
    expect_error(r,
                 R"({"edits": [{"cage": 0, "vertex": 1, "offset": [1,0,0], "position": [0,0,0]}]})",
                 "exactly one of \"position\" or \"offset\"");
    expect_error(r, R"({"edits": [{"cage": 0, "ring": "top", "position": [0,0,0]}]})",
                 "\"position\" moves one vertex");
    expect_error(r, R"({"edits": [{"cage": 0, "ring": 5, "offset": [0,0,0]}]})",
                 "ring 5 does not exist");
    expect_error(r, R"({"edits": [{"cage": 0, "vertex": 1, "offset": [1,"x",0]}]})",
                 "array of 3 numbers");
    expect_error(r, R"({"edits": [{"cage": 0, "offset": [1,0,0]}]})", "exactly one of \"vertex\"");
}

TEST(CageEdits, RingsSplitTheCageAlongItsAxis) {
    const Rigged r = rig_small_tree(3);
    const Cage& trunk = r.rig.cages[0];
    ASSERT_EQ(trunk.segments, 3);
    std::size_t total = 0;
    float previous = -1e30f;
    for (int slice = 0; slice <= 3; ++slice) {
        const std::vector<std::uint32_t> ring = cage_ring_vertices(r.rig, 0, slice);
        ASSERT_EQ(ring.size(), 4u) << "slice " << slice;
        total += ring.size();
        const std::span<const float> v = r.rig.cage_vertices(0);
        const float along =
            trunk.box.to_frame({v[3 * ring[0]], v[3 * ring[0] + 1], v[3 * ring[0] + 2]}).z;
        EXPECT_GT(along, previous);
        previous = along;
    }
    EXPECT_EQ(total, trunk.vertex_count);
}

TEST(CageEdits, PositionEditsPutTheVertexThereAndOffsetsAdd) {
    const Rigged r = rig_small_tree();
    ASSERT_GT(r.rig.cages.size(), 1u);
    const std::string json = R"({"edits": [
        {"cage": "branch_0", "ring": "top", "offset": [0.5, 0, 0]},
        {"cage": 1, "vertex": 3, "position": [2.0, 3.0, 0.25]},
        {"cage": 1, "vertex": 3, "offset": [0.0, 0.5, 0.0]}]})";
    Result<std::vector<CageEdit>> edits = parse_cage_edits(json, "edits.json", r.rig, r.model);
    ASSERT_TRUE(edits.ok()) << edits.error().message;
    const CageCarrier carrier = CageCarrier::build(r.rig, r.binding).value();
    std::vector<float> offsets(3 * r.binding.control_count(), 0.0f);
    apply_cage_edits(*edits, carrier, offsets);
    std::vector<float> positions(offsets.size());
    carrier.carry(offsets, positions);
    // The trunk's top ring moved by the offset, its bottom ring stayed.
    for (std::uint32_t k : cage_ring_vertices(r.rig, 0, 1))
        EXPECT_FLOAT_EQ(positions[3 * k] - r.rig.rest_vertices[3 * k], 0.5f);
    for (std::uint32_t k : cage_ring_vertices(r.rig, 0, 0))
        EXPECT_FLOAT_EQ(positions[3 * k], r.rig.rest_vertices[3 * k]);
    // The limb cage's vertex 3 is where the position edit put it, plus the later offset,
    // although its parent moved in between.
    const std::size_t at = 3 * r.rig.vertex_index(1, 3);
    EXPECT_NEAR(positions[at], 2.0f, 1e-5f);
    EXPECT_NEAR(positions[at + 1], 3.5f, 1e-5f);
    EXPECT_NEAR(positions[at + 2], 0.25f, 1e-5f);
}

TEST(CageEdits, JsonRoundTrip) {
    const Rigged r = rig_small_tree();
    const std::string json = R"({"edits": [{"cage": 0, "ring": "top", "offset": [0.5, -0.1, 0.2]},
                                           {"cage": 2, "vertex": 5, "position": [1, 2, 3]}]})";
    const std::vector<CageEdit> edits = parse_cage_edits(json, "a", r.rig, r.model).value();
    const std::vector<CageEdit> again =
        parse_cage_edits(cage_edits_json(edits), "b", r.rig, r.model).value();
    ASSERT_EQ(again.size(), edits.size());
    for (std::size_t i = 0; i < edits.size(); ++i) {
        EXPECT_EQ(again[i].cage, edits[i].cage);
        EXPECT_EQ(again[i].vertices, edits[i].vertices);
        EXPECT_EQ(again[i].kind, edits[i].kind);
        EXPECT_EQ(again[i].value, edits[i].value);
    }
}

}  // namespace
}  // namespace treecage
