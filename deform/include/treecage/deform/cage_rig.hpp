#pragma once
// The cages of a tree, built from its branch hierarchy: the editable description that
// build_binding() turns into packed weights.
//
// The paper's rig (depth 2): a global cage, the oriented box of the trunk, and a local cage per
// second-order branch, the oriented box of that branch with all its descendants. Deeper rigs
// nest a cage for every branch of order 3, 4, … up to the depth, each inside (and carried by)
// the cage of its parent branch. A branch rig (the paper's section 2.1) has one cage around a
// selected branch and its sub-branches and binds nothing else, so editing it moves that
// branch alone.

#include <cstdint>
#include <span>
#include <vector>

#include "treecage/deform/cage.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// The widest seam collar a rig supports, in parent radii (see BindOptions::seam_width): each
/// cage keeps the parent's skeleton this far around its junction.
inline constexpr float max_seam_width = 10.0f;

/// How to build the cages.
struct CageRigOptions {
    /// D, the number of cage levels: 1 = the root cage alone; 2 = the paper (trunk + a cage per
    /// second-order subtree); 3 and more nest a cage per third-order subtree and below. [1, 16]
    int depth = 2;
    /// S, segments of every box along its axis: 1 is the paper's box (8 vertices); S gives
    /// 4·(S+1) vertices so that the branch inside can bend. [1, 64]
    int segments = 1;
    /// Padding on every side of every box, as a fraction of the box's longest extent, so that
    /// each bound vertex lies strictly inside its own cage. (0, 1]
    float margin = 0.05f;
};

/// One cage: a closed box mesh around a branch (and, below the root, its sub-branches).
struct Cage {
    static constexpr std::int32_t no_parent = -1;

    int level = 0;                    ///< 0 = the root cage; a child is one deeper than its parent
    std::uint32_t branch = 0;         ///< the branch this cage is built around
    std::int32_t parent = no_parent;  ///< index of the cage that carries it; -1 for the root
    OrientedBox box;                  ///< the box, margin included
    int segments = 1;                 ///< slices along box.axes[2]
    std::uint32_t first_vertex = 0;   ///< its vertices in CageRig::rest_vertices, in vertices
    std::uint32_t vertex_count = 0;   ///< 4·(segments + 1)
    std::vector<std::uint32_t> triangles;  ///< #T×3 indices into this cage's own vertices
    /// The parent branch's skeleton around this branch's base (where the branch grows out of
    /// it), for the binding's seam collar; empty when the branch has no parent (the trunk).
    std::vector<SkeletonPoint> junction;
};

/// All the cages of a tree and which vertices each one binds. Plain data: build it with
/// build_cage_rig() or build_branch_cage_rig(), edit it if you like, then build_binding() checks
/// it and packs it.
struct CageRig {
    static constexpr std::int32_t no_cage = -1;

    /// Parents before children; cages[0] is the root (the trunk's cage, or the selected
    /// branch's). A limb's nested cages follow it contiguously (depth-first).
    std::vector<Cage> cages;
    /// Rest positions of every cage's vertices in one flat array, #K×3: cage c's vertex k is
    /// vertex cages[c].first_vertex + k. The per-frame controls of the deformer use the same
    /// layout, so "cage c, vertex k" is one index everywhere (see vertex_index()).
    std::vector<float> rest_vertices;
    /// Per branch of the tree: the deepest cage that binds its vertices (they are bound to that
    /// cage and all its ancestors), or no_cage for branches the rig leaves unbound.
    std::vector<std::int32_t> branch_cage;

    /// Total number of cage vertices #K over all cages.
    std::size_t vertex_count() const { return rest_vertices.size() / 3; }
    /// Flat index of vertex k of cage c.
    std::uint32_t vertex_index(std::size_t cage, std::uint32_t k) const {
        return cages[cage].first_vertex + k;
    }
    /// The rest positions of one cage's vertices, #C×3.
    std::span<const float> cage_vertices(std::size_t cage) const {
        return {rest_vertices.data() + 3 * std::size_t{cages[cage].first_vertex},
                3 * std::size_t{cages[cage].vertex_count}};
    }
};

/// The paper's global/local rig, nested to options.depth. The root cage is the oriented box of
/// the trunk's own vertices (branch 0), its axis along the trunk's skeleton (base → tip); below
/// it, every branch of order 2..depth with at least one vertex in its subtree gets the oriented
/// box of its subtree (its vertices and all its descendants', leaves included), its axis along
/// its own skeleton. Every tree vertex is bound. Errors: a tree that fails validate(), options
/// out of range, a branch whose skeleton has zero length, a trunk without vertices.
Result<CageRig> build_cage_rig(const TreeModel& model, const CageRigOptions& options);

/// The paper's local deformation (section 2.1): a root cage around `branch` and all its
/// descendants, with nested cages for its sub-branches when options.depth > 1. Only that
/// subtree's vertices are bound; every other branch maps to no_cage, so an edit leaves the rest
/// of the tree exactly where it was. Errors as build_cage_rig(), and a branch out of range.
Result<CageRig> build_branch_cage_rig(const TreeModel& model, std::uint32_t branch,
                                      const CageRigOptions& options);

}  // namespace treecage
