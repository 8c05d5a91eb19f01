// glTF export and import: what is written follows the spec (and tinygltf 2.7's pitfalls are
// avoided), and a tree read back is the tree that was written, bit for bit.

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "test_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/gltf_io.hpp"
#include "treecage/engine/tree_io.hpp"
#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

using nlohmann::json;

// small_tree with three leaf quads, their triangles interleaved with the bark's (so that
// splitting into one primitive per material has an order to restore).
TreeModel leafy_small_tree() {
    TreeModel tree = test::small_tree();
    std::vector<std::uint32_t> leaf_triangles;
    auto add_leaf = [&](glm::vec3 at, glm::vec3 along, glm::vec3 side, std::uint32_t branch) {
        const auto first = static_cast<std::uint32_t>(tree.mesh.positions.size());
        const glm::vec3 normal = glm::normalize(glm::cross(along, side));
        const glm::vec2 uvs[4] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
        int k = 0;
        for (glm::vec3 p : {at, at + along, at + along + side, at + side}) {
            tree.mesh.positions.push_back(p);
            tree.mesh.normals.push_back(normal);
            tree.mesh.uvs.push_back(uvs[k++]);
            tree.mesh.branch_ids.push_back(branch);
            tree.mesh.materials.push_back(Material::leaf);
        }
        leaf_triangles.insert(leaf_triangles.end(),
                              {first, first + 1, first + 2, first, first + 2, first + 3});
    };
    add_leaf({0.74f, 2.28f, 0.24f}, {0.05f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.03f}, 3);
    add_leaf({0.66f, 2.11f, 0.15f}, {0.04f, 0.02f, 0.0f}, {0.0f, 0.0f, 0.03f}, 3);
    add_leaf({-0.45f, 2.85f, 0.15f}, {0.0f, 0.05f, 0.0f}, {0.03f, 0.0f, 0.0f}, 2);
    // Interleave: leaf triangle pairs after the 10th, 200th and 300th bark triangle.
    std::vector<std::uint32_t>& indices = tree.mesh.indices;
    for (int leaf = 2; leaf >= 0; --leaf) {
        const std::size_t at = 3 * std::size_t(leaf == 0 ? 10 : leaf == 1 ? 200 : 300);
        indices.insert(indices.begin() + static_cast<std::ptrdiff_t>(at),
                       leaf_triangles.begin() + 6 * leaf, leaf_triangles.begin() + 6 * leaf + 6);
    }
    return tree;
}

template <class T>
bool bitwise_equal(const std::vector<T>& a, const std::vector<T>& b) {
    return a.size() == b.size() &&
           (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_identical_trees(const TreeModel& written, const TreeModel& read) {
    EXPECT_TRUE(bitwise_equal(written.mesh.positions, read.mesh.positions));
    EXPECT_TRUE(bitwise_equal(written.mesh.normals, read.mesh.normals));
    EXPECT_TRUE(bitwise_equal(written.mesh.uvs, read.mesh.uvs));
    EXPECT_EQ(written.mesh.indices, read.mesh.indices);
    EXPECT_EQ(written.mesh.branch_ids, read.mesh.branch_ids);
    EXPECT_EQ(written.mesh.materials, read.mesh.materials);
    ASSERT_EQ(written.branches.size(), read.branches.size());
    for (std::size_t b = 0; b < written.branches.size(); ++b) {
        const Branch& w = written.branches[b];
        const Branch& r = read.branches[b];
        EXPECT_EQ(w.name, r.name);
        EXPECT_EQ(w.parent, r.parent);
        EXPECT_EQ(w.order, r.order);
        EXPECT_EQ(w.attach_parameter, r.attach_parameter);
        ASSERT_EQ(w.skeleton.size(), r.skeleton.size());
        for (std::size_t k = 0; k < w.skeleton.size(); ++k) {
            EXPECT_EQ(w.skeleton[k].position, r.skeleton[k].position);
            EXPECT_EQ(w.skeleton[k].radius, r.skeleton[k].radius);
        }
    }
}

json read_json(const std::string& path) {
    std::ifstream in(path);
    return json::parse(in);
}

TEST(GltfIo, GlbRoundTripIsExact) {
    const test::ScratchDir dir("gltf-roundtrip");
    const TreeModel tree = leafy_small_tree();
    ASSERT_TRUE(validate(tree, "tree").ok());
    const std::string path = dir.file("tree.glb");
    const Status saved = save_tree_glb(tree, path);
    ASSERT_TRUE(saved.ok()) << saved.error().message;
    Result<ImportedTree> loaded = load_tree(path);
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::treecage_extras);
    expect_identical_trees(tree, loaded->model);
}

TEST(GltfIo, GltfWithBinRoundTripIsExact) {
    const test::ScratchDir dir("gltf-bin");
    const TreeModel tree = leafy_small_tree();
    const std::string path = dir.file("tree.gltf");
    ASSERT_TRUE(save_tree_glb(tree, path).ok());
    ASSERT_TRUE(std::filesystem::exists(dir.file("tree.bin")));
    const json document = read_json(path);
    EXPECT_EQ(document["buffers"][0]["uri"], "tree.bin");
    EXPECT_EQ(document["buffers"][0]["byteLength"],
              std::filesystem::file_size(dir.file("tree.bin")));
    Result<ImportedTree> loaded = load_tree(path);
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    expect_identical_trees(tree, loaded->model);
}

TEST(GltfIo, GeneratedTreeRoundTripIsExact) {
    const test::ScratchDir dir("gltf-generated");
    Result<TreeParameters> parameters = preset_parameters("apple");
    ASSERT_TRUE(parameters.ok());
    Result<TreeModel> tree = generate_tree(*parameters, GenerateOptions{});
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    ASSERT_TRUE(save_tree_glb(*tree, dir.file("apple.glb")).ok());
    Result<ImportedTree> loaded = load_tree(dir.file("apple.glb"));
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    expect_identical_trees(*tree, loaded->model);
}

TEST(GltfIo, WritesWhatTheSpecAndViewersNeed) {
    const test::ScratchDir dir("gltf-structure");
    const TreeModel tree = leafy_small_tree();
    ASSERT_TRUE(save_tree_glb(tree, dir.file("tree.gltf")).ok());
    const json document = read_json(dir.file("tree.gltf"));
    EXPECT_EQ(document["asset"]["version"], "2.0");

    // Materials: brown bark, green double-sided leaf, both metal-free.
    std::map<std::string, json> materials;
    for (const json& m : document["materials"])
        materials[m["name"]] = m;
    ASSERT_TRUE(materials.contains("bark") && materials.contains("leaf"));
    const json bark = materials["bark"]["pbrMetallicRoughness"]["baseColorFactor"];
    const json leaf = materials["leaf"]["pbrMetallicRoughness"]["baseColorFactor"];
    EXPECT_GT(bark[0].get<double>(), bark[2].get<double>());  // red > blue: brown
    EXPECT_GT(leaf[1].get<double>(), leaf[0].get<double>());  // green dominates
    EXPECT_GT(leaf[1].get<double>(), leaf[2].get<double>());
    EXPECT_EQ(materials["leaf"].value("doubleSided", false), true);
    EXPECT_EQ(materials["bark"].value("doubleSided", false), false);
    // tinygltf 2.7 writes an empty emissiveFactor unless it is set; absent or three numbers.
    for (const char* name : {"bark", "leaf"})
        EXPECT_TRUE(!materials[name].contains("emissiveFactor") ||
                    materials[name]["emissiveFactor"].size() == 3u)
            << name;

    // One primitive per material, explicitly TRIANGLES, sharing the vertex attributes.
    const json& primitives = document["meshes"][0]["primitives"];
    ASSERT_EQ(primitives.size(), 2u);
    for (const json& p : primitives) {
        EXPECT_EQ(p["mode"], 4);
        for (const char* name : {"POSITION", "NORMAL", "TEXCOORD_0", "_BRANCH_ID"})
            EXPECT_TRUE(p["attributes"].contains(name)) << name;
        EXPECT_EQ(p["attributes"], primitives[0]["attributes"]);
    }
    const json& position =
        document["accessors"][primitives[0]["attributes"]["POSITION"].get<int>()];
    const Bounds bounds = mesh_bounds(tree.mesh);
    for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(position["min"][k].get<float>(), bounds.min[k]);
        EXPECT_EQ(position["max"][k].get<float>(), bounds.max[k]);
    }
    EXPECT_EQ(position["count"], tree.mesh.vertex_count());

    // Nodes: every one an object with a name (tinygltf writes an all-default node as null);
    // one per branch, named after it, children = child branches.
    std::map<std::string, const json*> by_name;
    for (const json& node : document["nodes"]) {
        ASSERT_TRUE(node.is_object());
        ASSERT_TRUE(node.contains("name"));
        by_name[node["name"]] = &node;
    }
    for (std::size_t b = 0; b < tree.branches.size(); ++b) {
        ASSERT_TRUE(by_name.contains(tree.branches[b].name)) << tree.branches[b].name;
        std::vector<std::string> children;
        for (const json& c : by_name[tree.branches[b].name]->value("children", json::array()))
            children.push_back(document["nodes"][c.get<int>()]["name"]);
        std::vector<std::string> expected;
        for (const Branch& other : tree.branches)
            if (other.parent == static_cast<std::int32_t>(b)) expected.push_back(other.name);
        std::sort(children.begin(), children.end());
        std::sort(expected.begin(), expected.end());
        EXPECT_EQ(children, expected) << tree.branches[b].name;
    }
    // The full hierarchy in extras.
    const json& ours = document["extras"]["treecage"];
    EXPECT_EQ(ours["version"], 1);
    ASSERT_EQ(ours["branches"].size(), tree.branches.size());
    EXPECT_EQ(ours["branches"][3]["parent"], 1);
    EXPECT_EQ(ours["branches"][3]["order"], 3);
}

TEST(GltfIo, WithoutHierarchyTheFileIsAPlainMeshAndInferenceRecoversIt) {
    const test::ScratchDir dir("gltf-plain");
    const TreeModel tree = leafy_small_tree();
    GltfSaveOptions options;
    options.hierarchy = false;
    ASSERT_TRUE(save_tree_glb(tree, dir.file("plain.gltf"), options).ok());
    const json document = read_json(dir.file("plain.gltf"));
    EXPECT_FALSE(document.contains("extras"));
    EXPECT_EQ(document["nodes"].size(), 1u);
    EXPECT_FALSE(document["meshes"][0]["primitives"][0]["attributes"].contains("_BRANCH_ID"));

    Result<ImportedTree> loaded = load_tree(dir.file("plain.gltf"));
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::inference);
    ASSERT_TRUE(loaded->report.inference.has_value());
    const TreeModel& model = loaded->model;
    ASSERT_EQ(model.branches.size(), tree.branches.size());
    // Same vertex sets, same parents (inferred ids are a relabelling).
    std::map<std::uint32_t, std::uint32_t> to_truth;
    for (std::size_t v = 0; v < tree.mesh.vertex_count(); ++v) {
        auto [it, inserted] = to_truth.emplace(model.mesh.branch_ids[v], tree.mesh.branch_ids[v]);
        ASSERT_EQ(it->second, tree.mesh.branch_ids[v]) << "vertex " << v;
    }
    for (std::size_t b = 1; b < model.branches.size(); ++b)
        EXPECT_EQ(static_cast<std::int32_t>(to_truth[model.branches[b].parent]),
                  tree.branches[to_truth[static_cast<std::uint32_t>(b)]].parent);
    // The mesh itself came through exactly (one primitive per material, runs not needed
    // for positions).
    EXPECT_TRUE(bitwise_equal(tree.mesh.positions, model.mesh.positions));
}

TEST(GltfIo, OurSkinReadsBackAsTheHierarchy) {
    const test::ScratchDir dir("gltf-skin");
    const TreeModel tree = leafy_small_tree();
    GltfSaveOptions options;
    options.hierarchy = false;
    options.skin = true;
    ASSERT_TRUE(save_tree_glb(tree, dir.file("skinned.glb"), options).ok());
    Result<ImportedTree> loaded = load_tree(dir.file("skinned.glb"));
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::gltf_skin);
    const TreeModel& model = loaded->model;
    ASSERT_EQ(model.branches.size(), tree.branches.size());
    // Joints keep the branch names; parents-first order is the tree's own.
    for (std::size_t b = 0; b < tree.branches.size(); ++b) {
        EXPECT_EQ(model.branches[b].name, tree.branches[b].name);
        EXPECT_EQ(model.branches[b].parent, tree.branches[b].parent);
        EXPECT_EQ(model.branches[b].order, tree.branches[b].order);
    }
    EXPECT_EQ(model.mesh.branch_ids, tree.mesh.branch_ids);
    // Positions are skinned at rest (joint · inverse bind = identity): unchanged.
    EXPECT_TRUE(bitwise_equal(tree.mesh.positions, model.mesh.positions));
    // Skeletons fitted to each joint's vertices start at the branch base.
    for (std::size_t b = 0; b < tree.branches.size(); ++b)
        EXPECT_LT(glm::distance(model.branches[b].skeleton.front().position,
                                tree.branches[b].skeleton.front().position),
                  0.25f * tree.branches[b].skeleton.front().radius + 1e-3f);
}

TEST(GltfIo, ThirdPartySkinTakesTheStrongestJoint) {
    // tests/data/skinned_tree.gltf: a trunk and a limb joint; every vertex is weighted to both
    // (trunk vertices 0.8/0.2, limb vertices 0.3/0.7).
    Result<ImportedTree> loaded = load_tree(std::string(TREECAGE_TEST_DATA) + "/skinned_tree.gltf");
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::gltf_skin);
    const TreeModel& model = loaded->model;
    ASSERT_EQ(model.branches.size(), 2u);
    EXPECT_EQ(model.branches[0].name, "Trunk");
    EXPECT_EQ(model.branches[1].name, "Limb");
    EXPECT_EQ(model.branches[1].parent, 0);
    EXPECT_EQ(model.branches[1].order, 2);
    const std::size_t trunk_vertices = 32;  // 4 rings of 8
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        EXPECT_EQ(model.mesh.branch_ids[v], v < trunk_vertices ? 0u : 1u) << v;
    // The limb starts near its joint (0, 1.2, 0), halfway up the trunk.
    EXPECT_LT(glm::distance(model.branches[1].skeleton.front().position, glm::vec3(0, 1.2f, 0)),
              0.05f);
    EXPECT_NEAR(model.branches[1].attach_parameter, 0.6f, 0.05f);
}

TEST(GltfIo, SaveRefusesOtherExtensionsAndUnwritablePathsWithoutLeavingFiles) {
    const test::ScratchDir dir("gltf-unwritable");
    const TreeModel tree = test::small_tree();
    const Status wrong = save_tree_glb(tree, dir.file("tree.fbx"));
    ASSERT_FALSE(wrong.ok());
    EXPECT_NE(wrong.error().message.find("tree.fbx"), std::string::npos);

    const std::string missing_folder = dir.file("no/such/folder/tree.glb");
    const Status failed = save_tree_glb(tree, missing_folder);
    ASSERT_FALSE(failed.ok());
    EXPECT_NE(failed.error().message.find(missing_folder), std::string::npos)
        << failed.error().message;
    const std::string gltf_path = dir.file("nowhere/tree.gltf");
    const Status failed_gltf = save_tree_glb(tree, gltf_path);
    ASSERT_FALSE(failed_gltf.ok());
    EXPECT_NE(failed_gltf.error().message.find("nowhere"), std::string::npos);
    // Nothing was left behind: no partial files, no temporaries.
    EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

TEST(GltfIo, OverwritingKeepsTheOldFileUntilTheNewOneIsComplete) {
    const test::ScratchDir dir("gltf-overwrite");
    const std::string path = dir.file("tree.glb");
    ASSERT_TRUE(save_tree_glb(test::small_tree(), path).ok());
    const auto first_size = std::filesystem::file_size(path);
    ASSERT_TRUE(save_tree_glb(leafy_small_tree(), path).ok());
    EXPECT_NE(std::filesystem::file_size(path), first_size);
    std::size_t files = 0;
    for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(dir.path()))
        ++files;
    EXPECT_EQ(files, 1u);  // no temporary left beside it
    Result<ImportedTree> loaded = load_tree(path);
    ASSERT_TRUE(loaded.ok());
    expect_identical_trees(leafy_small_tree(), loaded->model);
}

TEST(GltfIo, TinygltfReadsOurFileAsValidGltf) {
    // A second reader's view: tinygltf parses the binary, finds TRIANGLES and named nodes.
    const test::ScratchDir dir("gltf-tinygltf");
    ASSERT_TRUE(save_tree_glb(leafy_small_tree(), dir.file("tree.glb")).ok());
    tinygltf::TinyGLTF loader;
    tinygltf::Model model;
    std::string error, warning;
    ASSERT_TRUE(loader.LoadBinaryFromFile(&model, &error, &warning, dir.file("tree.glb"))) << error;
    EXPECT_TRUE(warning.empty()) << warning;
    for (const tinygltf::Primitive& p : model.meshes[0].primitives)
        EXPECT_EQ(p.mode, TINYGLTF_MODE_TRIANGLES);
    for (const tinygltf::Node& n : model.nodes)
        EXPECT_FALSE(n.name.empty());
}

}  // namespace
}  // namespace treecage
