#pragma once
// Wavefront OBJ: a tree as text, with one group per branch and a bark and a leaf material.

#include <string>
#include <string_view>

#include "treecage/engine/hierarchy_inference.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

struct ObjSaveOptions {
    /// `g <branch name>` before each run of faces of one branch (a face belongs to the branch
    /// of its first vertex). Off: no groups, the file carries no hierarchy at all.
    bool branch_groups = true;
    /// Also write the hierarchy as <stem>.skeleton.json beside the .obj (docs/skeleton-format.md),
    /// so that load_tree() reads the tree back with its exact hierarchy. Ignored without groups.
    bool skeleton_file = true;
};

/// Writes `model` to `path` (.obj) and the materials to <stem>.mtl beside it: `bark` (brown)
/// and `leaf` (green). Vertices keep their order and faces theirs; coordinates are written
/// with the shortest text that reads back to the same float (uv v is flipped to OBJ's bottom-up
/// convention, which costs at most one rounding). Files appear whole or not at all; an error
/// names the path that could not be written. Precondition: validate(model) passed.
Status save_tree_obj(const TreeModel& model, const std::string& path,
                     const ObjSaveOptions& options = {});

/// Parses OBJ text: `v` (extra w or colour values ignored), `vt`, `vn`, `f` with any of
/// v, v/vt, v//vn, v/vt/vn corners (negative = relative to the end; polygons are fan-
/// triangulated), `g`/`o` groups (the last `g` after an `o`, else the `o`), `usemtl` (a
/// name with leaf, leaves, foliage, needle or frond in it is leaf, anything else bark).
/// A position keeps its index as vertex index unless it is used with different vt/vn/material,
/// which adds vertices after the last position. Missing normals are computed from the faces,
/// missing uvs are zero. Errors name `where` and the line: bad numbers, NaN or infinite
/// coordinates, indices out of range, faces with fewer than three corners, binary data.
Result<ImportedMesh> parse_obj(std::string_view text, const std::string& where);

/// Reads and parses an OBJ file; errors name the path.
Result<ImportedMesh> read_obj(const std::string& path);

}  // namespace treecage
