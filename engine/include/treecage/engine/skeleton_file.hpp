#pragma once
// The sidecar skeleton file: a tree's branch hierarchy as JSON, for meshes that do not carry
// one (OBJ, glTF without a skin, a mesh welded into one piece). Format: docs/skeleton-format.md.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "treecage/engine/hierarchy_inference.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// How mesh vertices find their branch.
enum class VertexAssignment {
    automatic,   ///< groups when every vertex's group names a branch, else vertices
    groups,      ///< a vertex belongs to the branch its group (OBJ g/o, glTF node) names
    components,  ///< each connected piece goes whole to the branch most of its vertices choose
    vertices,    ///< each vertex goes to the branch whose bark is nearest (leaves stay whole)
};

/// One branch as the file gives it.
struct SkeletonFileBranch {
    std::string name;
    std::string parent;                     ///< name of the parent; empty for the trunk
    std::vector<SkeletonPoint> skeleton;    ///< base to tip, at least two points
    std::optional<float> attach_parameter;  ///< computed from the base when absent
    std::vector<std::string> groups;  ///< mesh groups that belong to it (besides its own name)
};

struct SkeletonFile {
    VertexAssignment assignment = VertexAssignment::automatic;
    std::vector<SkeletonFileBranch> branches;  ///< in file order
};

/// Parses and checks skeleton JSON: unique names, exactly one root, parents that exist, no
/// cycles, at least two finite points per branch, radii ≥ 0, attach parameters in [0,1].
/// Errors start with `where` and say which branch and what is wrong.
Result<SkeletonFile> parse_skeleton_file(std::string_view json_text, const std::string& where);

/// Reads and parses a skeleton file; errors name the path.
Result<SkeletonFile> read_skeleton_file(const std::string& path);

/// The JSON for `model`'s hierarchy (version 1, assignment "groups", branches parents first).
std::string skeleton_file_json(const TreeModel& model);

/// Writes skeleton_file_json(model) to `path`, whole or not at all.
Status save_skeleton_file(const TreeModel& model, const std::string& path);

/// The sidecar a mesh file has by default: <folder>/<stem>.skeleton.json.
std::string default_skeleton_path(const std::string& mesh_path);

/// A tree from a mesh and a skeleton file: branches parents first (order = depth, missing
/// attach parameters = the base projected onto the parent), vertices assigned as the file
/// says. `notes` receives what was done (e.g. vertices whose group named no branch).
/// Errors (prefixed by `where`) for an invalid mesh or a "groups" assignment the mesh has no
/// groups for.
Result<TreeModel> apply_skeleton_file(const SkeletonFile& skeleton, const ImportedMesh& mesh,
                                      const std::string& where, std::vector<std::string>& notes);

}  // namespace treecage
