#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "test_support.hpp"
#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

void expect_error(const TreeModel& model, const std::string& fragment) {
    const Status status = validate(model, "tree.glb");
    ASSERT_FALSE(status.ok()) << "expected an error mentioning '" << fragment << "'";
    EXPECT_NE(status.error().message.find("tree.glb: "), std::string::npos)
        << status.error().message;
    EXPECT_NE(status.error().message.find(fragment), std::string::npos) << status.error().message;
}

TEST(Validate, AcceptsTheSmallTree) {
    const Status status = validate(test::small_tree(), "small");
    EXPECT_TRUE(status.ok()) << (status.ok() ? "" : status.error().message);
}

TEST(Validate, EmptyMesh) {
    expect_error(TreeModel{}, "empty");
}

TEST(Validate, IndexOutOfRange) {
    TreeModel model = test::small_tree();
    model.mesh.indices[7] = static_cast<std::uint32_t>(model.mesh.positions.size());
    expect_error(model, "out of range");
}

TEST(Validate, NanAndInfiniteCoordinates) {
    TreeModel model = test::small_tree();
    model.mesh.positions[5].y = std::numeric_limits<float>::quiet_NaN();
    expect_error(model, "vertex 5 has a NaN or infinite coordinate");
    model = test::small_tree();
    model.mesh.positions[9].x = std::numeric_limits<float>::infinity();
    expect_error(model, "vertex 9");
}

TEST(Validate, VertexWithNoBranch) {
    TreeModel model = test::small_tree();
    model.mesh.branch_ids[3] = 99;
    expect_error(model, "vertex 3 has no branch");
}

TEST(Validate, DanglingParent) {
    TreeModel model = test::small_tree();
    model.branches[2].parent = 17;
    expect_error(model, "names parent 17, which does not exist");
}

TEST(Validate, Cycle) {
    TreeModel model = test::small_tree();
    model.branches[1].parent = 3;  // 1 → 3 → 1
    expect_error(model, "cycle");
}

TEST(Validate, SecondRoot) {
    TreeModel model = test::small_tree();
    model.branches[2].parent = Branch::no_parent;
    expect_error(model, "only the trunk");
}

TEST(Validate, OrderMustFollowParent) {
    TreeModel model = test::small_tree();
    model.branches[3].order = 2;
    expect_error(model, "order");
}

TEST(Validate, BranchVerticesGroupsEveryVertexOnce) {
    const TreeModel model = test::small_tree();
    const BranchVertices groups = branch_vertices(model);
    std::size_t total = 0;
    for (std::size_t b = 0; b < model.branches.size(); ++b)
        for (std::uint32_t v : groups.of(b)) {
            EXPECT_EQ(model.mesh.branch_ids[v], b);
            ++total;
        }
    EXPECT_EQ(total, model.mesh.vertex_count());
}

}  // namespace
}  // namespace treecage
