// OBJ export and import: groups per branch, bark and leaf materials, exact coordinates, and a
// parser that takes what other tools write (polygons, negative indices, missing vt/vn).

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <glm/geometric.hpp>

#include "test_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/obj_io.hpp"
#include "treecage/engine/tree_io.hpp"
#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

std::string slurp(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream out;
    out << in.rdbuf();
    return out.str();
}

TreeModel with_a_leaf(TreeModel tree) {
    const auto first = static_cast<std::uint32_t>(tree.mesh.positions.size());
    for (glm::vec3 p : {glm::vec3(0.74f, 2.28f, 0.24f), glm::vec3(0.79f, 2.28f, 0.24f),
                        glm::vec3(0.79f, 2.28f, 0.27f)}) {
        tree.mesh.positions.push_back(p);
        tree.mesh.normals.emplace_back(0, 1, 0);
        tree.mesh.uvs.emplace_back(0.25f, 0.75f);
        tree.mesh.branch_ids.push_back(3);
        tree.mesh.materials.push_back(Material::leaf);
    }
    tree.mesh.indices.insert(tree.mesh.indices.end(), {first, first + 2, first + 1});
    return tree;
}

TEST(ObjIo, RoundTripWithGroupsAndSkeletonFileIsExact) {
    const test::ScratchDir dir("obj-roundtrip");
    const TreeModel tree = with_a_leaf(test::small_tree());
    const std::string path = dir.file("tree.obj");
    const Status saved = save_tree_obj(tree, path);
    ASSERT_TRUE(saved.ok()) << saved.error().message;
    EXPECT_TRUE(std::filesystem::exists(dir.file("tree.mtl")));
    EXPECT_TRUE(std::filesystem::exists(dir.file("tree.skeleton.json")));

    Result<ImportedTree> loaded = load_tree(path);
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::skeleton_file);
    const TreeModel& read = loaded->model;
    ASSERT_EQ(read.mesh.vertex_count(), tree.mesh.vertex_count());
    EXPECT_EQ(std::memcmp(read.mesh.positions.data(), tree.mesh.positions.data(),
                          tree.mesh.positions.size() * sizeof(glm::vec3)),
              0);
    EXPECT_EQ(std::memcmp(read.mesh.normals.data(), tree.mesh.normals.data(),
                          tree.mesh.normals.size() * sizeof(glm::vec3)),
              0);
    for (std::size_t v = 0; v < tree.mesh.vertex_count(); ++v) {
        // OBJ's v runs bottom-up: written as 1 − v and read back, one rounding at most.
        EXPECT_EQ(read.mesh.uvs[v].x, tree.mesh.uvs[v].x);
        EXPECT_NEAR(read.mesh.uvs[v].y, tree.mesh.uvs[v].y, 6e-8f);
    }
    EXPECT_EQ(read.mesh.indices, tree.mesh.indices);
    EXPECT_EQ(read.mesh.materials, tree.mesh.materials);
    EXPECT_EQ(read.mesh.branch_ids, tree.mesh.branch_ids);
    ASSERT_EQ(read.branches.size(), tree.branches.size());
    for (std::size_t b = 0; b < tree.branches.size(); ++b) {
        EXPECT_EQ(read.branches[b].name, tree.branches[b].name);
        EXPECT_EQ(read.branches[b].parent, tree.branches[b].parent);
        EXPECT_EQ(read.branches[b].order, tree.branches[b].order);
        EXPECT_EQ(read.branches[b].attach_parameter, tree.branches[b].attach_parameter);
        ASSERT_EQ(read.branches[b].skeleton.size(), tree.branches[b].skeleton.size());
        for (std::size_t k = 0; k < tree.branches[b].skeleton.size(); ++k) {
            EXPECT_EQ(read.branches[b].skeleton[k].position, tree.branches[b].skeleton[k].position);
            EXPECT_EQ(read.branches[b].skeleton[k].radius, tree.branches[b].skeleton[k].radius);
        }
    }
}

TEST(ObjIo, WritesGroupsPerBranchAndBarkAndLeafMaterials) {
    const test::ScratchDir dir("obj-groups");
    const TreeModel tree = with_a_leaf(test::small_tree());
    ASSERT_TRUE(save_tree_obj(tree, dir.file("tree.obj")).ok());
    const std::string obj = slurp(dir.file("tree.obj"));
    EXPECT_NE(obj.find("mtllib tree.mtl\n"), std::string::npos);
    for (const Branch& b : tree.branches)
        EXPECT_NE(obj.find("\ng " + b.name + "\n"), std::string::npos) << b.name;
    EXPECT_NE(obj.find("usemtl bark\n"), std::string::npos);
    EXPECT_NE(obj.find("usemtl leaf\n"), std::string::npos);
    const std::string mtl = slurp(dir.file("tree.mtl"));
    EXPECT_NE(mtl.find("newmtl bark"), std::string::npos);
    EXPECT_NE(mtl.find("newmtl leaf"), std::string::npos);

    // Without groups: no g lines, no skeleton file.
    ObjSaveOptions plain;
    plain.branch_groups = false;
    ASSERT_TRUE(save_tree_obj(tree, dir.file("plain.obj"), plain).ok());
    EXPECT_EQ(slurp(dir.file("plain.obj")).find("\ng "), std::string::npos);
    EXPECT_FALSE(std::filesystem::exists(dir.file("plain.skeleton.json")));
}

TEST(ObjIo, WithoutGroupsInferenceRecoversAGeneratedTree) {
    const test::ScratchDir dir("obj-generated");
    Result<TreeParameters> parameters = preset_parameters("apple");
    ASSERT_TRUE(parameters.ok());
    GenerateOptions options;
    options.seed = 2;
    options.leaves = false;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    ObjSaveOptions plain;
    plain.branch_groups = false;
    ASSERT_TRUE(save_tree_obj(*tree, dir.file("apple.obj"), plain).ok());
    Result<ImportedTree> loaded = load_tree(dir.file("apple.obj"));
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::inference);
    const TreeModel& model = loaded->model;
    ASSERT_EQ(model.branches.size(), tree->branches.size());
    std::map<std::uint32_t, std::uint32_t> to_truth;
    for (std::size_t v = 0; v < tree->mesh.vertex_count(); ++v) {
        auto [it, inserted] = to_truth.emplace(model.mesh.branch_ids[v], tree->mesh.branch_ids[v]);
        ASSERT_EQ(it->second, tree->mesh.branch_ids[v]) << "vertex " << v;
    }
    std::size_t wrong = 0;
    for (std::size_t b = 1; b < model.branches.size(); ++b)
        if (static_cast<std::int32_t>(to_truth[model.branches[b].parent]) !=
            tree->branches[to_truth[static_cast<std::uint32_t>(b)]].parent)
            ++wrong;
    EXPECT_EQ(wrong, 0u);
}

TEST(ObjIo, ParsesPolygonsNegativeIndicesAndMissingAttributes) {
    const std::string text =
        "# a quad and a pentagon, mixed corner styles\n"
        "o first\n"
        "v 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "vn 0 0 1\n"
        "usemtl Bark_Material\n"
        "f 1/1/1 2/2/1 3/3/1 4/4/1\n"
        "g second\n"
        "v 0 0 1\nv 1 0 1\nv 1.5 0.5 1\nv 1 1 1\nv 0 1 1\n"
        "usemtl Leaves_01\n"
        "f -5 -4 -3 -2 \\\n -1\n";
    Result<ImportedMesh> mesh = parse_obj(text, "mixed.obj");
    ASSERT_TRUE(mesh.ok()) << mesh.error().message;
    EXPECT_EQ(mesh->vertex_count(), 9u);
    ASSERT_EQ(mesh->indices.size(), 3u * (2 + 3));  // quad → 2, pentagon → 3 (fan)
    EXPECT_EQ(std::vector<std::uint32_t>(mesh->indices.begin(), mesh->indices.begin() + 6),
              (std::vector<std::uint32_t>{0, 1, 2, 0, 2, 3}));
    EXPECT_EQ(std::vector<std::uint32_t>(mesh->indices.begin() + 6, mesh->indices.end()),
              (std::vector<std::uint32_t>{4, 5, 6, 4, 6, 7, 4, 7, 8}));
    // Materials by name, uvs flipped to glTF's top-down v, normals given or computed.
    EXPECT_EQ(mesh->materials[0], Material::bark);
    EXPECT_EQ(mesh->materials[6], Material::leaf);
    EXPECT_EQ(mesh->uvs[2], glm::vec2(1.0f, 0.0f));
    EXPECT_EQ(mesh->uvs[6], glm::vec2(0.0f, 0.0f));  // no vt: zero
    EXPECT_EQ(mesh->normals[0], glm::vec3(0, 0, 1));
    for (std::size_t v = 4; v < 9; ++v) {
        EXPECT_NEAR(glm::length(mesh->normals[v]), 1.0f, 1e-6f);
        EXPECT_NEAR(std::abs(mesh->normals[v].z), 1.0f, 1e-6f);  // the pentagon lies in z = 1
    }
    // Groups: the object name, then the g inside it.
    ASSERT_EQ(mesh->group_names.size(), 2u);
    EXPECT_EQ(mesh->group_names[mesh->groups[0]], "first");
    EXPECT_EQ(mesh->group_names[mesh->groups[5]], "second");
}

TEST(ObjIo, APositionUsedWithDifferentUvsBecomesTwoVertices) {
    const std::string text =
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
        "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\n"
        "f 1/1 2/2 3/3\n"
        "f 2/5 4/4 3/3\n";  // position 2 again, with another uv: a seam
    Result<ImportedMesh> mesh = parse_obj(text, "seam.obj");
    ASSERT_TRUE(mesh.ok()) << mesh.error().message;
    ASSERT_EQ(mesh->vertex_count(), 5u);  // positions keep their index; the seam copy is last
    EXPECT_EQ(mesh->positions[4], mesh->positions[1]);
    EXPECT_EQ(mesh->indices, (std::vector<std::uint32_t>{0, 1, 2, 4, 3, 2}));
    EXPECT_EQ(mesh->uvs[4], glm::vec2(0.5f, 0.5f));
    EXPECT_EQ(mesh->uvs[1], glm::vec2(1.0f, 1.0f));
    EXPECT_TRUE(mesh->groups.empty());  // no g/o lines: no grouping
}

TEST(ObjIo, ParseErrorsNameTheFileAndLine) {
    struct Case {
        const char* text;
        const char* expected;
    };
    for (const Case& c :
         {Case{"v 0 0 0\nv 1 0\nf 1 2 3\n", "bad.obj:2: cannot read vertex"},
          Case{"v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n",
               "bad.obj:2: vertex coordinate is NaN or infinite"},
          Case{"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
               "bad.obj:4: face uses vertex 4, but the file has only 3"},
          Case{"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 -7 2\n", "bad.obj:4: face index -7"},
          Case{"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n",
               "face uses texture coordinate 1, but the file has only 0"},
          Case{"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "bad.obj:4: face has 2 corners"},
          Case{"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 x 3\n", "bad.obj:4: cannot read face index 'x'"},
          Case{"v 0 0 0\n", "bad.obj: the mesh is empty"}}) {
        Result<ImportedMesh> mesh = parse_obj(c.text, "bad.obj");
        ASSERT_FALSE(mesh.ok()) << c.text;
        EXPECT_NE(mesh.error().message.find(c.expected), std::string::npos)
            << "got: " << mesh.error().message << "\nexpected: " << c.expected;
    }
}

TEST(ObjIo, SaveToAnUnwritableFolderFailsCleanly) {
    const test::ScratchDir dir("obj-unwritable");
    const std::string path = dir.file("missing/tree.obj");
    const Status failed = save_tree_obj(test::small_tree(), path);
    ASSERT_FALSE(failed.ok());
    EXPECT_NE(failed.error().message.find("missing/tree."), std::string::npos)
        << failed.error().message;
    EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

}  // namespace
}  // namespace treecage
