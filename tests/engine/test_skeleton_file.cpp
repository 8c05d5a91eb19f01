// The sidecar skeleton file: parsing and checking, and applying it to meshes by group, by
// piece and by vertex — including a mesh welded into one piece, which inference refuses.

#include <gtest/gtest.h>

#include <fstream>

#include <glm/geometric.hpp>

#include "test_support.hpp"
#include "treecage/engine/obj_io.hpp"
#include "treecage/engine/skeleton_file.hpp"
#include "treecage/engine/tree_io.hpp"
#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

ImportedMesh without_hierarchy(const TreeModel& model) {
    ImportedMesh mesh;
    mesh.positions = model.mesh.positions;
    mesh.normals = model.mesh.normals;
    mesh.uvs = model.mesh.uvs;
    mesh.indices = model.mesh.indices;
    mesh.materials = model.mesh.materials;
    return mesh;
}

// small_tree's bark welded into one piece: bridging triangles join each branch to its parent.
ImportedMesh welded_small_tree(const TreeModel& tree) {
    ImportedMesh mesh = without_hierarchy(tree);
    const BranchVertices per_branch = branch_vertices(tree);
    for (std::size_t b = 1; b < tree.branches.size(); ++b) {
        const auto parent = static_cast<std::size_t>(tree.branches[b].parent);
        mesh.indices.insert(mesh.indices.end(),
                            {per_branch.of(b)[0], per_branch.of(b)[1], per_branch.of(parent)[0]});
    }
    return mesh;
}

TEST(SkeletonFile, ParsesBranchesAndComputesWhatIsMissing) {
    const char* text = R"({
      "format": "treecage-skeleton", "version": 1, "assign": "components",
      "branches": [
        {"name": "limb", "parent": "trunk", "points": [[0, 1, 0, 0.05], [1, 2, 0, 0.02]],
         "groups": ["limb_mesh"]},
        {"name": "trunk", "points": [[0, 0, 0, 0.2], [0, 4, 0, 0.1]]}
      ]})";
    Result<SkeletonFile> file = parse_skeleton_file(text, "tree.skeleton.json");
    ASSERT_TRUE(file.ok()) << file.error().message;
    EXPECT_EQ(file->assignment, VertexAssignment::components);
    ASSERT_EQ(file->branches.size(), 2u);
    EXPECT_EQ(file->branches[0].parent, "trunk");
    EXPECT_EQ(file->branches[0].groups, std::vector<std::string>{"limb_mesh"});
    EXPECT_TRUE(file->branches[1].parent.empty());
    EXPECT_FALSE(file->branches[0].attach_parameter.has_value());

    // Applied: the trunk comes first (parents first), the limb's attach parameter is its base
    // projected onto the trunk (y = 1 of 4).
    TreeModel tree;
    test::add_tube_branch(tree, {0, 0, 0}, {0, 4, 0}, 0.2f, 0.1f, Branch::no_parent, 0.0f);
    test::add_tube_branch(tree, {0, 1, 0}, {1, 2, 0}, 0.05f, 0.02f, 0, 0.25f);
    std::vector<std::string> notes;
    Result<TreeModel> applied = apply_skeleton_file(*file, without_hierarchy(tree), "t", notes);
    ASSERT_TRUE(applied.ok()) << applied.error().message;
    EXPECT_TRUE(validate(*applied, "t").ok());
    EXPECT_EQ(applied->branches[0].name, "trunk");
    EXPECT_EQ(applied->branches[1].parent, 0);
    EXPECT_EQ(applied->branches[1].order, 2);
    EXPECT_NEAR(applied->branches[1].attach_parameter, 0.25f, 1e-6f);
    EXPECT_EQ(applied->mesh.branch_ids, tree.mesh.branch_ids);  // each tube whole to its branch
}

TEST(SkeletonFile, JsonOfATreeReadsBackAsThatTree) {
    const TreeModel tree = test::small_tree();
    Result<SkeletonFile> file = parse_skeleton_file(skeleton_file_json(tree), "round");
    ASSERT_TRUE(file.ok()) << file.error().message;
    EXPECT_EQ(file->assignment, VertexAssignment::groups);
    ImportedMesh mesh = without_hierarchy(tree);
    for (const Branch& b : tree.branches)
        mesh.group_names.push_back(b.name);
    mesh.groups = tree.mesh.branch_ids;
    std::vector<std::string> notes;
    Result<TreeModel> applied = apply_skeleton_file(*file, mesh, "round", notes);
    ASSERT_TRUE(applied.ok()) << applied.error().message;
    EXPECT_EQ(applied->mesh.branch_ids, tree.mesh.branch_ids);
    for (std::size_t b = 0; b < tree.branches.size(); ++b) {
        EXPECT_EQ(applied->branches[b].name, tree.branches[b].name);
        EXPECT_EQ(applied->branches[b].parent, tree.branches[b].parent);
        EXPECT_EQ(applied->branches[b].attach_parameter, tree.branches[b].attach_parameter);
        EXPECT_EQ(applied->branches[b].skeleton[1].position, tree.branches[b].skeleton[1].position);
    }
}

TEST(SkeletonFile, VerticesOfAWeldedMeshGoToTheBarkTheyAreOn) {
    // One piece (inference refuses it); by vertex, each ring vertex goes to the branch whose
    // tube surface it lies on.
    const TreeModel tree = test::small_tree();
    const ImportedMesh blob = welded_small_tree(tree);
    EXPECT_EQ(connected_components(blob.positions, blob.indices, 0.0f).count, 1u);
    EXPECT_FALSE(infer_hierarchy(blob, "blob").ok());

    std::string json = skeleton_file_json(tree);
    json.replace(json.find("\"groups\""), 8, "\"vertices\"");
    Result<SkeletonFile> file = parse_skeleton_file(json, "blob.skeleton.json");
    ASSERT_TRUE(file.ok()) << file.error().message;
    std::vector<std::string> notes;
    Result<TreeModel> applied = apply_skeleton_file(*file, blob, "blob", notes);
    ASSERT_TRUE(applied.ok()) << applied.error().message;
    EXPECT_EQ(applied->mesh.branch_ids, tree.mesh.branch_ids);

    // By components the whole blob goes to one branch (the one most of its vertices choose).
    json.replace(json.find("\"vertices\""), 10, "\"components\"");
    file = parse_skeleton_file(json, "blob.skeleton.json");
    ASSERT_TRUE(file.ok());
    applied = apply_skeleton_file(*file, blob, "blob", notes);
    ASSERT_TRUE(applied.ok());
    const std::uint32_t first = applied->mesh.branch_ids.front();
    EXPECT_TRUE(std::all_of(applied->mesh.branch_ids.begin(), applied->mesh.branch_ids.end(),
                            [&](std::uint32_t id) { return id == first; }));
}

TEST(SkeletonFile, GroupsThatNameNoBranchFallBackToTheNearestAndAreReported) {
    const TreeModel tree = test::small_tree();
    ImportedMesh mesh = without_hierarchy(tree);
    mesh.group_names = {"branch_0", "branch_1", "mystery", "branch_3"};
    mesh.groups = tree.mesh.branch_ids;
    std::string json = skeleton_file_json(tree);
    Result<SkeletonFile> file = parse_skeleton_file(json, "g");
    ASSERT_TRUE(file.ok());
    std::vector<std::string> notes;
    Result<TreeModel> applied = apply_skeleton_file(*file, mesh, "g", notes);
    ASSERT_TRUE(applied.ok()) << applied.error().message;
    EXPECT_EQ(applied->mesh.branch_ids, tree.mesh.branch_ids);  // 'mystery' lies on branch_2
    ASSERT_EQ(notes.size(), 2u);
    EXPECT_NE(notes[1].find("'mystery'"), std::string::npos) << notes[1];

    // Assigning by group needs groups.
    mesh.groups.clear();
    mesh.group_names.clear();
    const Result<TreeModel> no_groups = apply_skeleton_file(*file, mesh, "g.obj", notes);
    ASSERT_FALSE(no_groups.ok());
    EXPECT_NE(no_groups.error().message.find("no groups"), std::string::npos);
}

TEST(SkeletonFile, LoadTreeUsesTheSidecarForAOneBlobMesh) {
    const std::string data = TREECAGE_TEST_DATA;
    // Without a sidecar: the blob is refused, with advice.
    const test::ScratchDir dir("skeleton-sidecar");
    std::filesystem::copy_file(data + "/one_blob.obj", dir.file("blob.obj"));
    Result<ImportedTree> refused = load_tree(dir.file("blob.obj"));
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("skeleton file"), std::string::npos);

    // Beside it as <stem>.skeleton.json: used by default.
    std::filesystem::copy_file(data + "/one_blob.skeleton.json", dir.file("blob.skeleton.json"));
    Result<ImportedTree> loaded = load_tree(dir.file("blob.obj"));
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::skeleton_file);
    EXPECT_EQ(loaded->report.skeleton_path, dir.file("blob.skeleton.json"));
    ASSERT_EQ(loaded->model.branches.size(), 2u);
    // The tube runs from y = 0 to 3; the leader is its top third.
    for (std::size_t v = 0; v < loaded->model.mesh.vertex_count(); ++v) {
        const float y = loaded->model.mesh.positions[v].y;
        if (y < 1.9f) {
            EXPECT_EQ(loaded->model.mesh.branch_ids[v], 0u) << y;
        } else if (y > 2.1f) {
            EXPECT_EQ(loaded->model.mesh.branch_ids[v], 1u) << y;
        }
    }

    // Named explicitly: it must exist.
    LoadOptions options;
    options.skeleton_path = dir.file("nope.skeleton.json");
    Result<ImportedTree> missing = load_tree(dir.file("blob.obj"), options);
    ASSERT_FALSE(missing.ok());
    EXPECT_NE(missing.error().message.find("nope.skeleton.json"), std::string::npos);
}

TEST(SkeletonFile, BadFilesSayWhatIsWrong) {
    struct Case {
        const char* json;
        const char* expected;
    };
    const char* points = R"([[0,0,0,0.1],[0,1,0,0.05]])";
    auto branch = [&](const char* name, const char* parent) {
        return std::string("{\"name\": \"") + name + "\", \"parent\": " + parent +
               ", \"points\": " + points + "}";
    };
    const std::string two_roots =
        "{\"branches\": [" + branch("a", "null") + ", " + branch("b", "null") + "]}";
    const std::string duplicate =
        "{\"branches\": [" + branch("a", "null") + ", " + branch("a", "\"a\"") + "]}";
    const std::string self =
        "{\"branches\": [" + branch("t", "null") + ", " + branch("a", "\"a\"") + "]}";
    const std::string all_parented =
        "{\"branches\": [" + branch("a", "\"b\"") + ", " + branch("b", "\"a\"") + "]}";
    for (const Case& c :
         {Case{"{\"branches\": [", "not valid JSON"}, Case{"[1, 2]", "a JSON object"},
          Case{"{\"version\": 2, \"branches\": []}", "version 2 is not supported"},
          Case{"{\"branches\": []}", "non-empty array"},
          Case{"{\"assign\": \"magic\", \"branches\": [1]}", "\"assign\" is \"magic\""},
          Case{"{\"branches\": [{\"name\": \"t\", \"points\": [[0,0,0,1]]}]}",
               "branch 't' (branches[0]): \"points\" must be an array of at least 2"},
          Case{"{\"branches\": [{\"name\": \"t\", \"points\": [[0,0,0,-1],[0,1,0,1]]}]}",
               "point 0 has a negative radius"},
          Case{"{\"branches\": [{\"name\": \"t\", \"points\": [[0,0,0],[0,1,0,1]]}]}",
               "point 0 must be [x, y, z, radius]"},
          Case{"{\"branches\": [{\"name\": \"t\", \"points\": [[0,0,0,1e39],[0,1,0,1]]}]}",
               "point 0 is not finite"},
          Case{two_roots.c_str(), "2 branches have no parent ('a', 'b')"},
          Case{duplicate.c_str(), "the name is used by an earlier branch too"},
          Case{self.c_str(), "branch 'a' is its own parent"},
          Case{all_parented.c_str(), "no branch is the trunk"}}) {
        Result<SkeletonFile> file = parse_skeleton_file(c.json, "bad.skeleton.json");
        ASSERT_FALSE(file.ok()) << c.json;
        EXPECT_NE(file.error().message.find("bad.skeleton.json: "), std::string::npos);
        EXPECT_NE(file.error().message.find(c.expected), std::string::npos)
            << "got: " << file.error().message << "\nexpected: " << c.expected;
    }
}

TEST(SkeletonFile, DefaultSidecarPathIsTheStemBesideTheMesh) {
    EXPECT_EQ(default_skeleton_path("/a/b/tree.obj"), "/a/b/tree.skeleton.json");
    EXPECT_EQ(default_skeleton_path("tree.glb"), "tree.skeleton.json");
}

}  // namespace
}  // namespace treecage
