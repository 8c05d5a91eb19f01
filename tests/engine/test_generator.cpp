// The procedural generator: presets, determinism, the hierarchy's geometry (children on their
// parent's surface, radii by the pipe model), detail that changes only the tessellation,
// leaves, and errors that name the bad parameter.

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <glm/geometric.hpp>

#include "treecage/engine/generator.hpp"
#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

// The details that give at least a million vertices (bark only), as docs/generator.md says.
constexpr float apple_million_detail = 10.5f;
constexpr float birch_million_detail = 5.5f;

TreeModel generate(const std::string& preset, std::uint32_t seed, float detail,
                   bool leaves = true) {
    Result<TreeParameters> parameters = preset_parameters(preset);
    EXPECT_TRUE(parameters.ok());
    GenerateOptions options;
    options.seed = seed;
    options.detail = detail;
    options.leaves = leaves;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    EXPECT_TRUE(tree.ok()) << (tree.ok() ? "" : tree.error().message);
    return tree.ok() ? std::move(tree).value() : TreeModel{};
}

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
    return a.size() == b.size() &&
           (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

bool same_skeletons(const TreeModel& a, const TreeModel& b) {
    if (a.branches.size() != b.branches.size()) return false;
    for (std::size_t i = 0; i < a.branches.size(); ++i) {
        const Branch &x = a.branches[i], &y = b.branches[i];
        if (x.name != y.name || x.parent != y.parent || x.order != y.order ||
            std::memcmp(&x.attach_parameter, &y.attach_parameter, sizeof(float)) != 0 ||
            !same_bytes(x.skeleton, y.skeleton))
            return false;
    }
    return true;
}

void expect_identical(const TreeModel& a, const TreeModel& b) {
    EXPECT_TRUE(same_bytes(a.mesh.positions, b.mesh.positions));
    EXPECT_TRUE(same_bytes(a.mesh.normals, b.mesh.normals));
    EXPECT_TRUE(same_bytes(a.mesh.uvs, b.mesh.uvs));
    EXPECT_TRUE(same_bytes(a.mesh.indices, b.mesh.indices));
    EXPECT_TRUE(same_bytes(a.mesh.branch_ids, b.mesh.branch_ids));
    EXPECT_TRUE(same_bytes(a.mesh.materials, b.mesh.materials));
    EXPECT_TRUE(same_skeletons(a, b));
}

/// FNV-1a over every array of the model: a fingerprint of the exact bits.
std::uint64_t fingerprint(const TreeModel& model) {
    std::uint64_t h = 0xcbf29ce484222325ull;
    auto add = [&](const void* data, std::size_t bytes) {
        const auto* p = static_cast<const unsigned char*>(data);
        for (std::size_t i = 0; i < bytes; ++i)
            h = (h ^ p[i]) * 0x100000001b3ull;
    };
    auto add_vector = [&](const auto& v) { add(v.data(), v.size() * sizeof(v[0])); };
    add_vector(model.mesh.positions);
    add_vector(model.mesh.normals);
    add_vector(model.mesh.uvs);
    add_vector(model.mesh.indices);
    add_vector(model.mesh.branch_ids);
    add_vector(model.mesh.materials);
    for (const Branch& branch : model.branches) {
        add_vector(branch.skeleton);
        add(&branch.attach_parameter, sizeof(float));
        add(&branch.parent, sizeof(branch.parent));
    }
    return h;
}

/// Cumulative arc-length fraction of each skeleton point.
std::vector<double> arc_fractions(const std::vector<SkeletonPoint>& skeleton) {
    std::vector<double> f(skeleton.size(), 0.0);
    for (std::size_t i = 1; i < skeleton.size(); ++i)
        f[i] = f[i - 1] + glm::distance(skeleton[i - 1].position, skeleton[i].position);
    for (double& x : f)
        x /= f.back();
    return f;
}

/// Distance from p to the polyline (the branch's axis).
float distance_to_axis(glm::vec3 p, const std::vector<SkeletonPoint>& skeleton) {
    float best = std::numeric_limits<float>::max();
    for (std::size_t i = 0; i + 1 < skeleton.size(); ++i) {
        const glm::vec3 a = skeleton[i].position, d = skeleton[i + 1].position - a;
        const float t = std::clamp(glm::dot(p - a, d) / glm::dot(d, d), 0.0f, 1.0f);
        best = std::min(best, glm::distance(p, a + t * d));
    }
    return best;
}

const std::vector<std::uint32_t> seeds = {1, 2, 7, 12345};

TEST(GeneratorPresets, NamesAndDefault) {
    const std::vector<std::string> names = preset_names();
    EXPECT_NE(std::find(names.begin(), names.end(), "apple"), names.end());
    EXPECT_NE(std::find(names.begin(), names.end(), "birch"), names.end());
    EXPECT_EQ(default_preset_name(), "apple");
    for (const std::string& name : names)
        EXPECT_TRUE(preset_parameters(name).ok()) << name;
}

TEST(GeneratorPresets, UnknownNameListsTheValidOnes) {
    const Result<TreeParameters> result = preset_parameters("oak");
    ASSERT_FALSE(result.ok());
    const std::string& message = result.error().message;
    EXPECT_NE(message.find("oak"), std::string::npos) << message;
    for (const std::string& name : preset_names())
        EXPECT_NE(message.find(name), std::string::npos) << message;
}

TEST(GeneratorDeterminism, SameSeedSameBits) {
    for (const std::string& preset : preset_names()) {
        SCOPED_TRACE(preset);
        expect_identical(generate(preset, 42, 1.0f), generate(preset, 42, 1.0f));
    }
}

TEST(GeneratorDeterminism, DifferentSeedsDiffer) {
    for (const std::string& preset : preset_names()) {
        const TreeModel a = generate(preset, 1, 1.0f), b = generate(preset, 2, 1.0f);
        EXPECT_FALSE(same_bytes(a.mesh.positions, b.mesh.positions)) << preset;
        EXPECT_FALSE(same_skeletons(a, b)) << preset;
    }
}

// The exact bits of two reference trees. Own PRNG, own sin/cos/exp/log, IEEE arithmetic and no
// FMA contraction make these the same on every machine and compiler. A deliberate change of a
// preset or of the generator changes them: update the constants in the same commit (and say so).
TEST(GeneratorDeterminism, GoldenFingerprints) {
    EXPECT_EQ(fingerprint(generate("apple", 1, 1.0f)), 13979596675808131882ull);
    EXPECT_EQ(fingerprint(generate("birch", 1, 1.0f)), 6587195635531350922ull);
}

TEST(GeneratorValidity, EveryPresetSeedAndDetailValidates) {
    for (const std::string& preset : preset_names())
        for (std::uint32_t seed : seeds)
            for (float detail : {0.1f, 1.0f, 2.5f})
                for (bool leaves : {true, false}) {
                    const TreeModel tree = generate(preset, seed, detail, leaves);
                    const Status status = validate(tree, preset);
                    EXPECT_TRUE(status.ok()) << preset << " seed " << seed << " detail " << detail
                                             << ": " << status.error().message;
                }
}

TEST(GeneratorValidity, NamesTrunkAndGrowthDirection) {
    for (const std::string& preset : preset_names()) {
        SCOPED_TRACE(preset);
        const TreeParameters parameters = *preset_parameters(preset);
        const TreeModel tree = generate(preset, 3, 1.0f);
        ASSERT_FALSE(tree.branches.empty());
        EXPECT_EQ(tree.branches[0].name, "trunk");
        EXPECT_EQ(tree.branches[0].order, 1);
        std::set<std::string> names;
        for (std::size_t b = 0; b < tree.branches.size(); ++b) {
            EXPECT_TRUE(names.insert(tree.branches[b].name).second) << tree.branches[b].name;
            if (b > 0) {
                EXPECT_EQ(tree.branches[b].name, "branch_" + std::to_string(b));
            }
        }
        // Grows along +Y from the origin, in metres.
        const std::vector<SkeletonPoint>& trunk = tree.branches[0].skeleton;
        EXPECT_EQ(trunk.front().position, glm::vec3(0.0f));
        EXPECT_GT(trunk.back().position.y, 0.9f * parameters.trunk_height);
        EXPECT_NEAR(skeleton_length(trunk), parameters.trunk_height,
                    1e-4f * parameters.trunk_height);
        const Bounds bounds = mesh_bounds(tree.mesh);
        EXPECT_GT(bounds.min.y, -0.05f);  // only the tilted base cap dips below the ground
        EXPECT_GT(bounds.max.y, parameters.trunk_height);
    }
}

TEST(GeneratorValidity, NormalsUnitAndOutwardTrianglesCounterClockwise) {
    for (const std::string& preset : preset_names()) {
        SCOPED_TRACE(preset);
        const TreeModel tree = generate(preset, 5, 1.0f);
        const Mesh& mesh = tree.mesh;
        for (const glm::vec3& n : mesh.normals)
            ASSERT_NEAR(glm::length(n), 1.0f, 1e-4f);
        // Bark normals point away from their own branch's axis.
        std::size_t inward = 0, bark = 0;
        for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
            if (mesh.materials[v] != Material::bark) continue;
            const std::vector<SkeletonPoint>& axis = tree.branches[mesh.branch_ids[v]].skeleton;
            float best = std::numeric_limits<float>::max();
            glm::vec3 foot{0.0f};
            for (std::size_t i = 0; i + 1 < axis.size(); ++i) {
                const glm::vec3 a = axis[i].position, d = axis[i + 1].position - a;
                const float t =
                    std::clamp(glm::dot(mesh.positions[v] - a, d) / glm::dot(d, d), 0.0f, 1.0f);
                const float dist = glm::distance(mesh.positions[v], a + t * d);
                if (dist < best) best = dist, foot = a + t * d;
            }
            if (best < 1e-5f) continue;  // cap centres lie on the axis
            ++bark;
            if (glm::dot(mesh.positions[v] - foot, mesh.normals[v]) <= 0.0f) ++inward;
        }
        // Only the trunk's flat base cap faces along the axis (−Y): a handful of vertices.
        EXPECT_GT(bark, 1000u);
        EXPECT_LT(inward, 200u);
        // Each triangle's winding agrees with its vertex normals: counter-clockwise from outside.
        std::size_t disagree = 0;
        for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
            const std::uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1],
                                c = mesh.indices[3 * t + 2];
            const glm::vec3 face = glm::cross(mesh.positions[b] - mesh.positions[a],
                                              mesh.positions[c] - mesh.positions[a]);
            if (glm::dot(face, mesh.normals[a] + mesh.normals[b] + mesh.normals[c]) <= 0.0f)
                ++disagree;
        }
        EXPECT_EQ(disagree, 0u);
    }
}

TEST(GeneratorHierarchy, OrdersOneToFour) {
    for (const std::string& preset : preset_names())
        for (std::uint32_t seed : seeds) {
            const TreeModel tree = generate(preset, seed, 0.5f, false);
            std::map<int, int> count;
            for (const Branch& branch : tree.branches)
                ++count[branch.order];
            EXPECT_EQ(count.size(), 4u) << preset << " seed " << seed;
            EXPECT_EQ(count[1], 1);
            for (int order = 2; order <= 4; ++order)
                EXPECT_GE(count[order], 3) << preset << " order " << order;
        }
}

// Every child's first skeleton point is on its parent's surface at attach_parameter, its mesh
// reaches inside the parent (no gap at the junction), and radii shrink outward.
TEST(GeneratorHierarchy, ChildrenStartOnTheirParentsSurfaceAndRadiiShrink) {
    for (const std::string& preset : preset_names())
        for (std::uint32_t seed : {1u, 2u}) {
            SCOPED_TRACE(preset + " seed " + std::to_string(seed));
            const TreeModel tree = generate(preset, seed, 1.0f, false);
            const BranchVertices by_branch = branch_vertices(tree);
            for (std::size_t b = 0; b < tree.branches.size(); ++b) {
                const Branch& branch = tree.branches[b];
                for (std::size_t i = 1; i < branch.skeleton.size(); ++i)
                    ASSERT_LE(branch.skeleton[i].radius, branch.skeleton[i - 1].radius)
                        << branch.name << " point " << i;
                if (b == 0) continue;
                const Branch& parent = tree.branches[static_cast<std::size_t>(branch.parent)];
                const SkeletonPoint at =
                    skeleton_point_at(parent.skeleton, branch.attach_parameter);
                const glm::vec3 base = branch.skeleton.front().position;
                // On the surface: 2 % of the parent's radius (the axis bends a little at nodes).
                EXPECT_NEAR(distance_to_axis(base, parent.skeleton), at.radius, 0.02f * at.radius)
                    << branch.name;
                EXPECT_NEAR(glm::distance(base, at.position), at.radius, 0.02f * at.radius)
                    << branch.name;
                EXPECT_LT(branch.skeleton.front().radius, at.radius) << branch.name;
                // The tube starts inside the parent: its deepest vertex is well within it.
                float deepest = std::numeric_limits<float>::max();
                for (std::uint32_t v : by_branch.of(b))
                    deepest = std::min(deepest,
                                       distance_to_axis(tree.mesh.positions[v], parent.skeleton));
                EXPECT_LT(deepest, 0.9f * at.radius) << branch.name;
            }
        }
}

// At each branching, r_parent,before^n = r_parent,after^n + Σ r_child^n (n = pipe_exponent)
// within 1 % of the children's share. The parent's skeleton has a point exactly where the
// children attach ("before") and the next point ends the short window over which it narrows
// ("after").
TEST(GeneratorHierarchy, PipeModelHoldsAtEveryBranching) {
    for (const std::string& preset : preset_names())
        for (std::uint32_t seed : {1u, 9u}) {
            SCOPED_TRACE(preset + " seed " + std::to_string(seed));
            const double n = preset_parameters(preset)->pipe_exponent;
            const TreeModel tree = generate(preset, seed, 0.5f, false);
            // Children grouped by parent and attach parameter (a whorl shares one node).
            std::map<std::pair<std::int32_t, float>, std::vector<std::size_t>> nodes;
            for (std::size_t b = 1; b < tree.branches.size(); ++b)
                nodes[{tree.branches[b].parent, tree.branches[b].attach_parameter}].push_back(b);
            std::size_t checked = 0;
            for (const auto& [key, children] : nodes) {
                const std::vector<SkeletonPoint>& parent =
                    tree.branches[static_cast<std::size_t>(key.first)].skeleton;
                const std::vector<double> f = arc_fractions(parent);
                std::size_t i = 0;
                for (std::size_t k = 1; k < f.size(); ++k)
                    if (std::abs(f[k] - key.second) < std::abs(f[i] - key.second)) i = k;
                ASSERT_LT(std::abs(f[i] - key.second), 1e-4) << "no skeleton point at the node";
                ASSERT_LT(i + 1, parent.size());
                const double before = std::pow(double(parent[i].radius), n);
                const double after = std::pow(double(parent[i + 1].radius), n);
                double share = 0.0;
                for (std::size_t c : children)
                    share += std::pow(double(tree.branches[c].skeleton.front().radius), n);
                EXPECT_NEAR(before - after, share, 0.01 * share + 1e-6 * before)
                    << "parent " << key.first << " at " << key.second;
                ++checked;
            }
            EXPECT_GT(checked, 100u);
        }
}

TEST(GeneratorDetail, ChangesVertexCountButNotTheBranches) {
    for (const std::string& preset : preset_names()) {
        SCOPED_TRACE(preset);
        const TreeModel reference = generate(preset, 11, 1.0f);
        std::size_t previous = 0;
        for (float detail : {0.1f, 0.5f, 1.0f, 2.0f, 3.7f}) {
            const TreeModel tree = generate(preset, 11, detail);
            EXPECT_TRUE(same_skeletons(tree, reference)) << "detail " << detail;
            EXPECT_GT(tree.mesh.vertex_count(), previous) << "detail " << detail;
            previous = tree.mesh.vertex_count();
        }
    }
}

TEST(GeneratorDetail, MillionVertexDetail) {
    for (const auto& [preset, detail] :
         {std::pair{"apple", apple_million_detail}, std::pair{"birch", birch_million_detail}}) {
        const TreeModel tree = generate(preset, 1, detail, false);
        EXPECT_GE(tree.mesh.vertex_count(), 1'000'000u) << preset;
        EXPECT_TRUE(validate(tree, preset).ok()) << preset;
    }
}

TEST(GeneratorDetail, CoarsestIsAboutTenThousandVertices) {
    const TreeModel tree = generate("apple", 1, 0.1f, false);
    EXPECT_LT(tree.mesh.vertex_count(), 15000u);
    EXPECT_GT(tree.mesh.vertex_count(), 3000u);
}

TEST(GeneratorLeaves, CarryTheirTwigsBranchAndLeafMaterial) {
    for (const std::string& preset : preset_names()) {
        SCOPED_TRACE(preset);
        const TreeParameters p = *preset_parameters(preset);
        const float reach = p.petiole_length + p.leaf_length * 1.05f + 0.02f;
        for (float detail : {0.25f, 1.0f, 3.0f}) {
            const TreeModel tree = generate(preset, 4, detail, true);
            std::vector<bool> has_children(tree.branches.size(), false);
            for (const Branch& branch : tree.branches)
                if (branch.parent >= 0)
                    has_children[static_cast<std::size_t>(branch.parent)] = true;
            std::size_t leaf_vertices = 0;
            std::set<std::uint32_t> leafy;
            for (std::size_t v = 0; v < tree.mesh.vertex_count(); ++v) {
                if (tree.mesh.materials[v] != Material::leaf) continue;
                ++leaf_vertices;
                const std::uint32_t id = tree.mesh.branch_ids[v];
                const Branch& twig = tree.branches[id];
                leafy.insert(id);
                ASSERT_FALSE(has_children[id])
                    << "leaf vertex " << v << " on " << twig.name << ", which has sub-branches";
                ASSERT_LT(distance_to_axis(tree.mesh.positions[v], twig.skeleton), reach)
                    << "leaf vertex " << v << " far from its twig " << twig.name;
            }
            EXPECT_GT(leaf_vertices, 1000u) << "detail " << detail;
            // Leaves are on the thinnest branches: most twigs carry some.
            EXPECT_GT(leafy.size(), tree.branches.size() / 2) << "detail " << detail;
            // Triangles never mix a leaf with bark.
            for (std::size_t t = 0; t < tree.mesh.indices.size(); t += 3) {
                const Material m = tree.mesh.materials[tree.mesh.indices[t]];
                ASSERT_EQ(tree.mesh.materials[tree.mesh.indices[t + 1]], m);
                ASSERT_EQ(tree.mesh.materials[tree.mesh.indices[t + 2]], m);
            }
        }
    }
}

TEST(GeneratorLeaves, AbsentWithoutLeavesAndTheBarkIsUnchanged) {
    for (const std::string& preset : preset_names()) {
        SCOPED_TRACE(preset);
        const TreeModel with = generate(preset, 8, 1.0f, true);
        const TreeModel without = generate(preset, 8, 1.0f, false);
        EXPECT_EQ(std::count(without.mesh.materials.begin(), without.mesh.materials.end(),
                             Material::leaf),
                  0);
        EXPECT_TRUE(same_skeletons(with, without));
        std::vector<glm::vec3> bark;
        for (std::size_t v = 0; v < with.mesh.vertex_count(); ++v)
            if (with.mesh.materials[v] == Material::bark) bark.push_back(with.mesh.positions[v]);
        EXPECT_TRUE(same_bytes(bark, without.mesh.positions));
    }
}

// ---------------------------------------------------------------------------------------------
// Bad input: an Error that names the parameter.

void expect_rejected(const TreeParameters& parameters, const GenerateOptions& options,
                     const std::string& name) {
    const Result<TreeModel> result = generate_tree(parameters, options);
    ASSERT_FALSE(result.ok()) << "expected an error naming " << name;
    EXPECT_NE(result.error().message.find(name), std::string::npos) << result.error().message;
}

void expect_rejected(const TreeParameters& parameters, const std::string& name) {
    expect_rejected(parameters, GenerateOptions{}, name);
}

TEST(GeneratorErrors, BadParametersNameTheField) {
    const TreeParameters good = *preset_parameters("apple");
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    TreeParameters p = good;
    p.trunk_height = nan;
    expect_rejected(p, "trunk_height");
    p = good;
    p.trunk_height = -2.0f;
    expect_rejected(p, "trunk_height");
    p = good;
    p.trunk_radius = 0.0f;
    expect_rejected(p, "trunk_radius");
    p = good;
    p.pipe_exponent = 10.0f;
    expect_rejected(p, "pipe_exponent");
    p = good;
    p.bud_load = inf;
    expect_rejected(p, "bud_load");
    p = good;
    p.trunk_segments = 0;
    expect_rejected(p, "trunk_segments");
    p = good;
    p.levels[1].angle_start_deg = nan;
    expect_rejected(p, "levels[1].angle_start_deg");
    p = good;
    p.levels[0].span_end = p.levels[0].span_start;
    expect_rejected(p, "levels[0].span_end");
    p = good;
    p.levels[2].nodes_per_metre = -1.0f;
    expect_rejected(p, "levels[2].nodes_per_metre");
    p = good;
    p.levels[0].whorl = 0;
    expect_rejected(p, "levels[0].whorl");
    p = good;
    p.levels.resize(5, p.levels.back());
    expect_rejected(p, "levels");
    p = good;
    p.leaf_length = -0.1f;
    expect_rejected(p, "leaf_length");
    p = good;
    p.leaf_droop = 2.0f;
    expect_rejected(p, "leaf_droop");
}

TEST(GeneratorErrors, BadDetail) {
    const TreeParameters p = *preset_parameters("birch");
    for (float detail : {0.0f, -1.0f, std::numeric_limits<float>::quiet_NaN(),
                         std::numeric_limits<float>::infinity(), 1000.0f}) {
        GenerateOptions options;
        options.detail = detail;
        expect_rejected(p, options, "detail");
    }
}

TEST(GeneratorErrors, TooManyBranchesIsAnErrorNotAnExplosion) {
    TreeParameters p = *preset_parameters("birch");
    for (BranchLevel& level : p.levels)
        level.nodes_per_metre = 400.0f;
    expect_rejected(p, "levels[");
}

// ---------------------------------------------------------------------------------------------
// Parameters other than the presets' also make valid trees.

TEST(GeneratorParameters, BareTrunkAndFiveOrders) {
    TreeParameters bare = *preset_parameters("apple");
    bare.levels.clear();
    Result<TreeModel> trunk = generate_tree(bare, GenerateOptions{});
    ASSERT_TRUE(trunk.ok()) << trunk.error().message;
    EXPECT_EQ(trunk->branches.size(), 1u);
    EXPECT_TRUE(validate(*trunk, "bare").ok());

    TreeParameters deep = *preset_parameters("apple");
    BranchLevel fifth = deep.levels.back();
    fifth.nodes_per_metre = 6.0f;
    fifth.length_ratio = 0.4f;
    deep.levels.push_back(fifth);
    Result<TreeModel> tree = generate_tree(deep, GenerateOptions{});
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    EXPECT_TRUE(validate(*tree, "deep").ok());
    int deepest = 0;
    for (const Branch& branch : tree->branches)
        deepest = std::max(deepest, branch.order);
    EXPECT_EQ(deepest, 5);
}

TEST(GeneratorParameters, WhorlsShareANode) {
    TreeParameters p = *preset_parameters("apple");
    p.levels[0].whorl = 3;
    p.levels[0].nodes_per_metre = 1.0f;
    Result<TreeModel> tree = generate_tree(p, GenerateOptions{});
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    EXPECT_TRUE(validate(*tree, "whorls").ok());
    std::map<float, int> limbs_at;
    for (const Branch& branch : tree->branches)
        if (branch.order == 2) ++limbs_at[branch.attach_parameter];
    ASSERT_FALSE(limbs_at.empty());
    for (const auto& [t, count] : limbs_at)
        EXPECT_EQ(count, 3) << "at " << t;
}

}  // namespace
}  // namespace treecage
