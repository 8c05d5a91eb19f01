#pragma once
// glTF 2.0 (.glb and .gltf + .bin) through tinygltf: a tree with bark and leaf materials, its
// branches as named nodes, and the whole hierarchy in `extras` so that it reads back exactly.

#include <string>
#include <vector>

#include "treecage/engine/hierarchy_inference.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

struct GltfSaveOptions {
    /// One node per branch (named by the branch, children = child branches, placed at the
    /// branch base), the hierarchy in the asset's `extras.treecage` and each vertex's branch as
    /// the custom attribute `_BRANCH_ID` (float, exact). Off: a plain mesh, no hierarchy.
    bool hierarchy = true;
    /// Also make the branch nodes the joints of a skin (JOINTS_0 / WEIGHTS_0: weight 1 on the
    /// vertex's branch), so that tools that read skins (Blender: an armature) see the branches.
    /// Without `hierarchy`, the skin alone carries the hierarchy.
    bool skin = false;
};

/// Writes `model` as glTF 2.0: binary when `path` ends in .glb, JSON + <stem>.bin beside it
/// when it ends in .gltf (anything else is an error). One mesh with a primitive per material
/// used (`bark`: brown; `leaf`: green, double-sided) sharing POSITION (with min/max), NORMAL,
/// TEXCOORD_0; 32-bit indices; mode TRIANGLES. Files appear whole or not at all; errors name
/// the path. Precondition: validate(model) passed.
Status save_tree_glb(const TreeModel& model, const std::string& path,
                     const GltfSaveOptions& options = {});

/// What a glTF file holds, as read_gltf() found it.
struct GltfContents {
    enum class Hierarchy { none, treecage_extras, skin };

    /// Every triangle primitive of the scene (the default one, else the first, else all root
    /// nodes) in world space; strips and fans become triangles, points and lines are skipped.
    /// Groups are the mesh nodes' names; a material whose name says leaf (leaf, leaves, foliage,
    /// needle, frond) or that blends or masks alpha is leaf.
    ImportedMesh mesh;
    /// Where `tree` came from; none: the file carries no hierarchy (tree is empty).
    Hierarchy hierarchy = Hierarchy::none;
    /// The tree with branches and branch ids, when the file carries a hierarchy: treecage's
    /// own extras (exact), else a skin (joints = branches, parents from the joint nodes, a
    /// vertex's branch = its joint of largest weight, skeletons fitted to each joint's vertices).
    TreeModel tree;
    std::vector<std::string> notes;  ///< reader warnings, skipped primitives, ignored extras
};

/// Reads a .glb or .gltf file (external .bin files and data URIs; images are not decoded).
/// Every accessor, buffer view and buffer is bounds-checked before it is read. Errors name the
/// path and the problem: a missing or truncated file, bad JSON, an accessor out of its
/// buffer, indices out of range, NaN or infinite coordinates, a file with no triangles,
/// compressed meshes (Draco, meshopt), which are not supported.
Result<GltfContents> read_gltf(const std::string& path);

}  // namespace treecage
