#pragma once
// The tree: a triangle mesh whose every vertex belongs to one branch, and the branch hierarchy.
// Conventions (glTF's): right-handed, +Y up, metres, counter-clockwise front faces; trees grow
// along +Y from the origin. Branch 0 is the trunk (order 1); a branch's parent has a smaller id.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

namespace treecage {

enum class Material : std::uint8_t { bark = 0, leaf = 1 };

/// Indexed triangle mesh with one branch id and one material per vertex.
struct Mesh {
    std::vector<glm::vec3> positions;       ///< #V
    std::vector<glm::vec3> normals;         ///< #V, unit length
    std::vector<glm::vec2> uvs;             ///< #V
    std::vector<std::uint32_t> indices;     ///< 3·#T, counter-clockwise seen from outside
    std::vector<std::uint32_t> branch_ids;  ///< #V, index into TreeModel::branches
    std::vector<Material> materials;        ///< #V

    std::size_t vertex_count() const { return positions.size(); }
    std::size_t triangle_count() const { return indices.size() / 3; }
};

/// A point of a branch's skeleton polyline: centre of the cross-section and its radius.
struct SkeletonPoint {
    glm::vec3 position{0.0f};
    float radius = 0.0f;
};

/// One branch of the hierarchy. Its own vertices are those whose Mesh::branch_ids name it.
struct Branch {
    static constexpr std::int32_t no_parent = -1;

    std::string name;                     ///< unique, e.g. "branch_12"
    std::int32_t parent = no_parent;      ///< index of the parent branch; -1 for the trunk
    int order = 1;                        ///< 1 = trunk, 2 = limbs on the trunk, ...
    std::vector<SkeletonPoint> skeleton;  ///< base to tip, at least two points
    float attach_parameter = 0.0f;        ///< where on the parent: arc-length fraction in [0,1]
};

/// A tree: mesh plus branch hierarchy. Plain data: build it, then validate() it.
struct TreeModel {
    Mesh mesh;
    std::vector<Branch> branches;
};

/// For each branch, the indices of its own vertices (CSR: offsets has #branches + 1 entries).
struct BranchVertices {
    std::vector<std::uint32_t> offsets;
    std::vector<std::uint32_t> vertices;

    std::span<const std::uint32_t> of(std::size_t branch) const {
        return {vertices.data() + offsets[branch], offsets[branch + 1] - offsets[branch]};
    }
};

/// Groups vertex indices by branch; within a branch they keep ascending order.
/// Precondition: every branch id is < model.branches.size() (validate() checks this).
BranchVertices branch_vertices(const TreeModel& model);

/// Arc length of a skeleton polyline.
float skeleton_length(std::span<const SkeletonPoint> skeleton);

/// Point and radius at arc-length fraction t ∈ [0,1] along a skeleton (clamped).
SkeletonPoint skeleton_point_at(std::span<const SkeletonPoint> skeleton, float t);

/// Axis-aligned bounds of the mesh positions; {0,0} for an empty mesh.
struct Bounds {
    glm::vec3 min{0.0f};
    glm::vec3 max{0.0f};
    glm::vec3 extent() const { return max - min; }
};
Bounds mesh_bounds(const Mesh& mesh);

/// Tree height: vertical (Y) extent of the mesh. Tolerances in tests are relative to it.
float tree_height(const TreeModel& model);

/// Per-vertex normals from area-weighted face normals (vertices no triangle uses get +Y).
void compute_vertex_normals(Mesh& mesh);

}  // namespace treecage
