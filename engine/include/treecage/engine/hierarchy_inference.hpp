#pragma once
// Recovering a branch hierarchy from a mesh that has none: the mesh as a reader hands it over
// (ImportedMesh), its connected parts, skeletons fitted to them, and the inference that turns
// "each branch is its own connected piece" into a TreeModel. See docs/import.md.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// A triangle mesh as read from a file, before it has branches. Readers fill every per-vertex
/// array (normals are computed when the file has none, missing uvs are zero).
struct ImportedMesh {
    std::vector<glm::vec3> positions;    ///< #V
    std::vector<glm::vec3> normals;      ///< #V
    std::vector<glm::vec2> uvs;          ///< #V, glTF convention (v = 0 at the image top)
    std::vector<std::uint32_t> indices;  ///< 3·#T
    std::vector<Material> materials;     ///< #V
    /// #V indices into group_names (OBJ `g`/`o`, glTF node names), or empty: no groups.
    std::vector<std::uint32_t> groups;
    std::vector<std::string> group_names;

    std::size_t vertex_count() const { return positions.size(); }
};

/// Checks what every later step relies on: per-vertex arrays of #V entries, a non-empty mesh,
/// 3·#T indices all < #V, finite coordinates. Messages start with `where`.
Status check_imported_mesh(const ImportedMesh& mesh, const std::string& where);

/// Connected pieces of a mesh. Two vertices are connected when a triangle uses both, or when
/// their positions lie within `weld_tolerance` of each other (exporters split vertices at uv
/// seams and normal creases; the pieces stay one piece).
struct MeshComponents {
    std::vector<std::uint32_t> component_of_vertex;  ///< #V, in [0, count)
    std::uint32_t count = 0;
    std::size_t welded_vertices = 0;  ///< vertices joined to another only by position
};

/// Components numbered in order of their lowest vertex index. `indices` must be < #positions.
MeshComponents connected_components(std::span<const glm::vec3> positions,
                                    std::span<const std::uint32_t> indices, float weld_tolerance);

/// Skeleton fitted to the vertices `vertices` (indices into `positions` and `normals`, #V
/// each; at least one vertex) of one piece, whose triangles are `triangles` (3·#T vertex
/// indices; may be empty): a polyline of 2–33 points along the piece, measured over its
/// surface when the triangles connect it (so hooks and bends are followed), else along the
/// principal axis, then refined as a principal curve. Each point is the centre of a slice of
/// vertices, found as the point one radius behind every vertex along its normal (exact for a tube,
/// even for a partial ring), with that radius; slices whose normals do not spread use the centroid
/// and the largest distance from the axis. Runs from the end with the lower Y to the other.
std::vector<SkeletonPoint> fit_skeleton(std::span<const glm::vec3> positions,
                                        std::span<const glm::vec3> normals,
                                        std::span<const std::uint32_t> triangles,
                                        std::span<const std::uint32_t> vertices);

/// Where a point lies relative to a skeleton seen as a swept tube of its radii.
struct SkeletonDistance {
    float axis_distance = 0.0f;  ///< distance to the polyline
    float radius = 0.0f;         ///< tube radius at the closest point
    float parameter = 0.0f;      ///< arc-length fraction in [0,1] of the closest point
    float gap() const { return axis_distance - radius; }  ///< < 0 inside the tube
};

/// Closest point of the skeleton polyline to `point` (a skeleton of one point is a sphere).
/// Precondition: the skeleton is not empty.
SkeletonDistance distance_to_skeleton(std::span<const SkeletonPoint> skeleton, glm::vec3 point);

/// For each point, the branch whose tube surface is nearest: min over branches of
/// |axis distance − radius| (a point on a branch's bark is at 0 from it, one buried inside a
/// parent is not). Returns #points branch indices; `branches` must not be empty and every
/// skeleton must have a point.
std::vector<std::uint32_t> nearest_branch_surface(std::span<const Branch> branches,
                                                  std::span<const glm::vec3> points);

/// What inference did, for the import report.
struct InferenceReport {
    std::size_t components = 0;           ///< connected pieces after welding
    std::size_t welded_vertices = 0;      ///< vertices joined to a piece only by position
    std::size_t branches = 0;             ///< pieces that became branches
    std::size_t leaves = 0;               ///< pieces carried by a branch (leaves, small flat parts)
    std::size_t loose_vertices = 0;       ///< vertices no triangle uses, given the nearest branch
    bool leaves_by_group = false;         ///< leaves took their group's branch (else the nearest)
    std::vector<std::string> notes;       ///< one line per decision worth knowing
    std::vector<std::string> unattached;  ///< pieces that touch no branch, and where they went
};

struct InferredTree {
    TreeModel model;
    InferenceReport report;
};

/// Infers the hierarchy of a tree whose branches are separate connected pieces (what most
/// tree generators write): pieces → branches with fitted skeletons, the trunk = the lowest
/// large piece, each other branch's base = the end that touches another branch, its parent =
/// the branch whose tube holds that base most deeply, leaves (leaf material, or small flat
/// pieces) → the branch nearest them (or their group's branch when every group is one branch).
/// Branches come out parents first; every vertex gets a branch. Errors (prefixed by `where`):
/// an invalid mesh, no bark, or bark that is one connected piece (needs a skeleton file).
Result<InferredTree> infer_hierarchy(const ImportedMesh& mesh, const std::string& where);

}  // namespace treecage
