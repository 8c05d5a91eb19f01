#pragma once
// The binding: the precomputed, immutable, packed weights that turn per-frame cage controls into
// mesh positions in one sparse product (the runtime object of the ozz pattern; the CageRig is
// its editable description). docs/cages-and-binding.md has the math and the layout.
//
// Per-frame input ("controls", #K×3 floats, the CageRig's flat cage-vertex layout): for every
// cage vertex, its displacement from its *carried rest position*. A root cage vertex's carried
// rest position is its rest position; a child cage's vertices are carried by their parent cage:
//     D_c = d_c + M_c · D_parent(c)        (D: displacement actually applied, d: control)
// where M_c holds the rest MVC of the child's vertices in the parent cage. All zeros is the rest
// pose. The paper's edit of the trunk cage is d_root = G' − G with the local controls zero; a
// spring simulation's state is d directly (springs pull each d toward 0).
//
// Mesh positions (equation (1) of the paper, in displacement form, generalised to nested cages):
//     x(v) = rest(v) + Σ_levels α_l Σ_k MVC_{l,k}(v) · D_{l,k}
// with α = (w, 1−w) for a vertex in the global cage and one local cage (the paper), α = (1) for
// a trunk vertex, and α_l = w(1−w)^l, α_deepest = (1−w)^depth below. Near a junction the seam
// collar (BindOptions::seam_width) raises w toward 1 so the branch's base follows its parent.
// Folding the α's and the carrying M into the weights gives x = rest + W · controls with W
// dense over the vertex's cage chain only.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>

#include "treecage/deform/cage_rig.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// How to build a binding.
struct BindOptions {
    /// w of the paper's equation (1): the share of the parent (global) cage against the child
    /// (local) one, in [0, 1]. The paper uses 0.2 (apple) and 0.3 (birch).
    float global_weight = 0.2f;
    /// The seam collar, in radii of the parent branch: a branch's vertices on and inside its
    /// parent's surface follow the parent's deformation exactly (the junction cannot open), and
    /// blend smoothly into equation (1) over this much beyond the surface. 0 = equation (1)
    /// everywhere, exactly the paper. [0, max_seam_width]
    float seam_width = 2.0f;
    /// OpenMP threads for the precomputation; 0 = all available. A mesh under 65536 vertices is
    /// bound on one thread. The result does not depend on the thread count.
    int threads = 0;
};

/// What a binding says about one cage (a copy of the rig's, for the runtime).
struct BoundCage {
    std::uint32_t first_control = 0;  ///< first vertex in the flat control layout
    std::uint32_t vertex_count = 0;   ///< #C
    std::int32_t parent = -1;         ///< carrying cage, -1 for a root
    std::uint32_t branch = 0;         ///< the branch it was built around
    int level = 0;                    ///< 0 for the root
};

/// Packed precomputed weights. Immutable, move-only, one allocation.
class Binding {
public:
    /// Vertices per weight block: a run's weights are stored 8 vertices wide (structure of
    /// arrays inside a block) so the deformer's inner loop is a vertical SIMD multiply-add.
    static constexpr int lanes = 8;

    Binding(Binding&&) noexcept = default;
    Binding& operator=(Binding&&) noexcept = default;
    Binding(const Binding&) = delete;
    Binding& operator=(const Binding&) = delete;
    ~Binding() = default;

    std::size_t vertex_count() const { return vertex_count_; }
    /// #K, cage vertices over all cages; the controls are #K×3 floats.
    std::size_t control_count() const { return cage_rest_.size() / 3; }
    std::size_t cage_count() const { return cages_.size(); }
    float global_weight() const { return global_weight_; }

    std::span<const BoundCage> cages() const { return cages_; }
    /// Rest positions of all cage vertices, #K×3, in the control layout.
    std::span<const float> cage_rest_positions() const { return cage_rest_; }
    /// M_c of cage c: #C_c × #C_parent row-major, the rest MVC of the cage's vertices in its
    /// parent cage (what carries it). Empty for a root.
    std::span<const float> carry_weights(std::size_t cage) const;

    /// Most nonzero weights any vertex has (the length of the longest cage chain's controls).
    std::size_t max_weights_per_vertex() const { return max_weights_; }
    /// The folded weights of one vertex: writes (control index, weight) pairs, returns how many.
    /// Both spans need max_weights_per_vertex() entries. x(v) = rest(v) + Σ weight · control.
    std::size_t vertex_weights(std::uint32_t vertex, std::span<std::uint32_t> controls,
                               std::span<float> weights) const;
    /// Rest position of a vertex (as stored: the deformer's output for zero controls).
    void rest_position(std::uint32_t vertex, std::span<float, 3> position) const;

    /// Bytes one deformer frame must stream: the packed data it reads once (weights, rest
    /// positions, and for normals the weight gradients and rest normals), the controls, and the
    /// positions (and normals) it writes. Divide by a measured bandwidth for the frame's bound.
    std::size_t frame_traffic_bytes(bool with_normals) const;
    /// Size of the one allocation.
    std::size_t size_bytes() const { return storage_size_; }

private:
    friend struct DeformJob;
    friend class BindingBuilder;
    Binding() = default;

    // A stretch of consecutive vertices bound to the same chain of cages (or to none).
    struct Run {
        std::uint32_t first_vertex;
        std::uint32_t vertex_count;
        std::uint32_t chain;          // deepest cage of the chain, or no_chain (unbound)
        std::uint32_t weight_offset;  // first float of its blocks in weights_
        std::uint32_t first_block;    // its first block's entry in normal_blocks_
    };
    static constexpr std::uint32_t no_chain = 0xffffffffu;

    struct FreeStorage {
        void operator()(std::byte* p) const;
    };

    std::unique_ptr<std::byte, FreeStorage> storage_;
    std::size_t storage_size_ = 0;
    std::size_t vertex_count_ = 0;
    std::size_t max_weights_ = 0;
    float global_weight_ = 0.0f;

    std::span<const BoundCage> cages_;
    std::span<const std::uint32_t> carry_offsets_;  // #cages + 1, into carry_weights_
    std::span<const float> carry_weights_;
    std::span<const float> cage_rest_;               // #K×3
    std::span<const std::uint32_t> chain_offsets_;   // #cages + 1, into chain_controls_
    std::span<const std::uint32_t> chain_controls_;  // per chain: its control indices, in order
    std::span<const Run> runs_;                      // by first_vertex
    // Per run, its blocks of (K + 3) rows × lanes floats: the K weight rows (one per chain
    // control), then rest x, y, z. Blocks are aligned to the vertex index: block b of a run that
    // starts at vertex f holds vertices f − f mod lanes + b·lanes …, the lanes outside the run
    // holding zeros (so a whole block's output is aligned like the output array). 64-byte aligned.
    std::span<const float> weights_;
    // Per run, its blocks in groups of up to detail::group_blocks
    // (deform/src/detail/normal_groups.hpp): per group, the gradients of the chain's weights at
    // each block's centroid (3 rows of group_blocks floats per chain control; a fine block's
    // lanes are its vertices), then each block's rest normals (3 × lanes floats).
    std::span<const float> normal_groups_;
    // Per block, by Run::first_block: where its group is, its lane, whether it is fine.
    std::span<const std::uint32_t> normal_blocks_;
};

/// Precomputes the weights of every mesh vertex in its chain of cages (the rig's cage for its
/// branch and all that cage's ancestors) and the carrying weights of every child cage in its
/// parent, folds equation (1)'s blend and the carrying into them, and packs them with what the
/// normals need: the gradient of every folded weight once per block of Binding::lanes vertices
/// at its centroid, or per vertex in a seam collar's blend or a block spread far (central
/// differences of the same fold), and the unit rest normals (the mesh's, or the area-weighted
/// normals of its triangles where it has none, +Y for a vertex in none). `mesh` must be the one
/// the rig was built from (its rest pose). Errors: w outside [0, 1] or NaN, a seam width outside
/// [0, max_seam_width], a NaN or infinite vertex or normal, sizes that disagree, a branch id the
/// rig does not know, a cage that fails validate_cage, a rig whose parents or layout are
/// inconsistent, a mesh of 2³¹ vertices or more, packed data past 2³² floats.
Result<Binding> build_binding(const Mesh& mesh, const CageRig& rig, const BindOptions& options);

/// Absolute positions of all cage vertices for a frame's controls: parents first,
/// P_c = rest_c + D_c with D_c = d_c + M_c · D_parent. controls and cage_positions: #K×3 each,
/// allocated by the caller, not overlapping. Allocates nothing.
void cage_positions_from_controls(const Binding& binding, std::span<const float> controls,
                                  std::span<float> cage_positions);

/// The inverse: the controls that put every cage vertex at the given absolute positions,
/// d_c = (P_c − rest_c) − M_c · (P_parent − rest_parent). Both #K×3, caller-allocated, not
/// overlapping. Allocates nothing.
void controls_from_cage_positions(const Binding& binding, std::span<const float> cage_positions,
                                  std::span<float> controls);

}  // namespace treecage
