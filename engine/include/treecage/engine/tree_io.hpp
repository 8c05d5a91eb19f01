#pragma once
// Reading and writing trees: load_tree() turns a .glb/.gltf/.obj file into a validated
// TreeModel and says where its hierarchy came from; save_tree() writes one. See docs/import.md.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "treecage/engine/gltf_io.hpp"
#include "treecage/engine/hierarchy_inference.hpp"
#include "treecage/engine/obj_io.hpp"
#include "treecage/engine/skeleton_file.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// Where a loaded tree's branch hierarchy came from, in the order load_tree() tries them.
enum class HierarchySource {
    treecage_extras,  ///< the glTF's own `extras.treecage` (written by save_tree_glb): exact
    gltf_skin,        ///< the glTF's skin: joints are branches
    skeleton_file,    ///< a sidecar skeleton JSON (docs/skeleton-format.md)
    inference,        ///< inferred from the mesh's connected pieces
};

/// "treecage extras", "glTF skin", "skeleton file", "inference".
std::string_view to_string(HierarchySource source);

struct LoadOptions {
    /// A skeleton file to use. When given it must exist, and it wins over a hierarchy the mesh
    /// file carries. When absent, <folder>/<stem>.skeleton.json (then <file>.skeleton.json)
    /// beside the mesh is used if it exists and the mesh carries no hierarchy.
    std::optional<std::string> skeleton_path;
};

/// What load_tree() did, for the user.
struct ImportReport {
    HierarchySource hierarchy_source = HierarchySource::inference;
    std::string skeleton_path;                 ///< the skeleton file used, if any
    std::optional<InferenceReport> inference;  ///< when the hierarchy was inferred
    std::vector<std::string> notes;            ///< reader warnings and decisions, one per line
    std::vector<std::string> unattached;  ///< parts that touched no branch, and where they went
};

struct ImportedTree {
    TreeModel model;
    ImportReport report;
};

/// Loads a tree from `path` by its extension (.glb, .gltf, .obj; case-insensitive; anything
/// else is an error). The hierarchy comes from, in order: the glTF's treecage extras or skin,
/// a skeleton file, inference. The result has passed validate(). Errors name the file and the
/// problem (missing, truncated, garbage, indices out of range, NaN, empty mesh, a mesh in one
/// piece with nothing to tell its branches apart, a bad skeleton file).
Result<ImportedTree> load_tree(const std::string& path, const LoadOptions& options = {});

/// Writes `model` by the extension of `path`: .glb or .gltf (save_tree_glb, with the full
/// hierarchy) or .obj (save_tree_obj, with groups and a skeleton file). Anything else is an
/// error. Precondition: validate(model) passed.
Status save_tree(const TreeModel& model, const std::string& path);

}  // namespace treecage
