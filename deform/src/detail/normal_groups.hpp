#pragma once
// Private to treecage::deform: the layout the binding writes and the deformer reads for normals
// (docs/cages-and-binding.md §5–§6).
//
// A vertex's deformation is x(p) = p + Σ_k w_k(p) c_k, linear in its chain's controls c_k, so its
// Jacobian is J = I + Σ_k c_k ⊗ ∇w_k and a normal maps by the cofactor n' ∝ cof(J)·n. ∇w varies
// at the scale of the cages, not of the 8 consecutive vertices of a weight block (a stretch of a
// ring), so the binding stores the gradient of every folded chain weight once per block, at the
// block's centroid. Per run, consecutive blocks go in *groups* of up to group_blocks: per group,
// for each chain control k, three rows of group_blocks floats (∂w_k/∂x, ∂w_k/∂y, ∂w_k/∂z, lane =
// block in the group), then, for each block of the group, its rest normals as 3 rows (x, y, z)
// of block_lanes floats. Unused gradient lanes hold zeros, and so do a block's unused normals.
//
// Where the gradient changes too much across a block — in a seam collar, where the blend of two
// levels' fields turns over a few parent radii, and in a block whose vertices lie far apart (a
// coarse mesh) — the block is *fine*: a group of its own whose gradient lanes are its vertices
// (each at the vertex itself), then its rest normals.
//
// Every block has a uint32 entry: (group offset in floats ÷ 8) << entry_offset_shift, plus
// fine_block_bit for a fine block, plus the block's lane in its group (0 for a fine block).

#include <cstddef>
#include <cstdint>

namespace treecage::detail {

/// Vertices per weight block (Binding::lanes).
inline constexpr std::size_t block_lanes = 8;
/// Blocks per normal group: the lanes of the gradient rows.
inline constexpr std::size_t group_blocks = 8;

inline constexpr std::uint32_t entry_lane_mask = 7;
inline constexpr std::uint32_t fine_block_bit = 8;
inline constexpr int entry_offset_shift = 4;
/// Groups start at multiples of this many floats (their sizes are multiples of it).
inline constexpr std::size_t group_offset_unit = 8;

/// Floats of a group with `blocks` blocks for a chain of `width` controls.
constexpr std::size_t group_floats(std::size_t width, std::size_t blocks) {
    return 3 * width * group_blocks + 3 * block_lanes * blocks;
}

/// The deformer's unit of work, in blocks of block_lanes vertices: chunk c is vertices
/// [c·deform_chunk_vertices, (c + 1)·deform_chunk_vertices), handed to whichever thread is free.
/// A multiple of block_lanes, so a weight block (aligned to the vertex index, see Binding) never
/// spans two chunks.
inline constexpr std::size_t deform_chunk_vertices = 16384;

}  // namespace treecage::detail
