#pragma once
// Private to treecage::deform: the local surface frames of a block of vertices, from their fans
// of neighbours. The binding computes the rest frames with it and the deformer the deformed
// ones; one function for both makes the deformed frame at rest bit-identical to the rest frame.
//
// Layout (per block of frame_lanes consecutive vertices), general: `slots` rows of frame_lanes
// fan entries, row j holding entry j of every lane's fan list. An entry is a neighbour's vertex
// index; with fan_start_bit set it opens a new fan. A lane with fewer entries is padded with its
// own index plus fan_start_bit, which adds nothing, so every lane runs the same instructions.
// Uniform (most blocks of a tube mesh: a stretch of a ring): every lane's neighbour in a row is
// at the same offset from the lane's own vertex, so a row is one entry (see uniform_entry) and
// its neighbours are consecutive vertices, loaded without a gather.
//
// The arithmetic is written on 8-float vectors (GCC/Clang vector extensions): one AVX register
// in the AVX2 build of surface_frames, two SSE registers in the portable one. Element-wise IEEE
// operations, no FMA, so every path gives every lane the same bits as scalar code would.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

namespace treecage::detail {

inline constexpr std::uint32_t fan_start_bit = 0x80000000u;
inline constexpr int frame_lanes = 8;
/// In a block's slot count: the block is uniform.
inline constexpr std::uint32_t uniform_block_bit = 0x80000000u;
/// In a block's slot count: the block's frames come from the four-neighbour stencil (its four
/// rows are a, b, c, d of every lane; see stencil_frames), not from fans.
inline constexpr std::uint32_t stencil_block_bit = 0x40000000u;
inline constexpr std::uint32_t block_slot_mask = ~(uniform_block_bit | stencil_block_bit);

/// The deformer's unit of work, in blocks of frame_lanes vertices: chunk c is blocks
/// [c·deform_chunk_blocks, (c + 1)·deform_chunk_blocks). A block's normals are computed with its
/// chunk's positions when it reads no vertex of another chunk (see Binding's block reach).
inline constexpr std::size_t deform_chunk_blocks = 2048;
/// Inside a chunk the deformer computes positions and normals in batches of this many blocks
/// (2048 vertices: their positions, 24 KiB, stay in the cache until their normals are done).
inline constexpr std::size_t deform_batch_blocks = 256;
/// A block's reach when it reads a vertex of another chunk.
inline constexpr std::uint32_t foreign_reach = 0xffffffffu;

/// The vertices a block's frames read, [lo, hi] inclusive: its own (first_vertex … clamped to
/// vertex_count − 1) and its neighbours. entries and slots as for surface_frames.
inline void block_reach(const std::uint32_t* entries, std::uint32_t slots, std::size_t first_vertex,
                        std::size_t vertex_count, std::size_t& lo, std::size_t& hi) {
    lo = first_vertex;
    hi =
        (first_vertex + frame_lanes < vertex_count ? first_vertex + frame_lanes : vertex_count) - 1;
    const std::uint32_t rows = slots & block_slot_mask;
    if (slots & uniform_block_bit) {
        std::ptrdiff_t least = 0, most = 0;
        for (std::uint32_t j = 0; j < rows; ++j) {
            const std::ptrdiff_t offset = std::int32_t(entries[j]) >> 1;
            least = offset < least ? offset : least;
            most = offset > most ? offset : most;
        }
        lo = std::size_t(std::ptrdiff_t(lo) + least);
        hi = std::size_t(std::ptrdiff_t(hi) + most);
        return;
    }
    for (std::size_t i = 0; i < std::size_t{rows} * frame_lanes; ++i) {
        const std::size_t v = entries[i] & ~fan_start_bit;
        lo = v < lo ? v : lo;
        hi = v > hi ? v : hi;
    }
}

/// A uniform row's entry from its first lane's general entry: twice the offset from the lane's
/// vertex to its neighbour (two's complement), plus 1 for a fan start.
inline std::uint32_t uniform_entry(std::uint32_t lane0_entry, std::size_t lane0_vertex) {
    const std::int64_t offset =
        std::int64_t(lane0_entry & ~fan_start_bit) - std::int64_t(lane0_vertex);
    return std::uint32_t(offset * 2) | (lane0_entry & fan_start_bit ? 1u : 0u);
}

using Lanes8 = float __attribute__((vector_size(32)));
using Mask8 = std::int32_t __attribute__((vector_size(32)));

/// Frames of one block in registers: tangent, bitangent, normal per lane, and whether the lane
/// has one (−1, all ones, or 0). What block_frames and stencil_frames compute; inlined into their
/// callers, it never touches memory.
struct Frame8 {
    Lanes8 tx, ty, tz, bx, by, bz, nx, ny, nz;
    Mask8 valid;
};

/// f = (t, n × t, n) from the unit tangent t and unit normal n (by reference: 32-byte vectors by
/// value would change the ABI between the AVX and the portable code).
inline void set_frame(Frame8& f, const Lanes8& tx, const Lanes8& ty, const Lanes8& tz,
                      const Lanes8& nx, const Lanes8& ny, const Lanes8& nz, const Mask8& valid) {
    f.tx = tx;
    f.ty = ty;
    f.tz = tz;
    f.bx = ny * tz - nz * ty;
    f.by = nz * tx - nx * tz;
    f.bz = nx * ty - ny * tx;
    f.nx = nx;
    f.ny = ny;
    f.nz = nz;
    f.valid = valid;
}

/// Frames of one block in memory (the binding's view of a Frame8).
struct FrameBlock {
    float tx[frame_lanes], ty[frame_lanes], tz[frame_lanes];
    float bx[frame_lanes], by[frame_lanes], bz[frame_lanes];
    float nx[frame_lanes], ny[frame_lanes], nz[frame_lanes];
    std::int32_t valid[frame_lanes];  ///< −1 (all ones) or 0
};

inline void store_frames(const Frame8& in, FrameBlock& out) {
    std::memcpy(out.tx, &in.tx, sizeof out.tx);
    std::memcpy(out.ty, &in.ty, sizeof out.ty);
    std::memcpy(out.tz, &in.tz, sizeof out.tz);
    std::memcpy(out.bx, &in.bx, sizeof out.bx);
    std::memcpy(out.by, &in.by, sizeof out.by);
    std::memcpy(out.bz, &in.bz, sizeof out.bz);
    std::memcpy(out.nx, &in.nx, sizeof out.nx);
    std::memcpy(out.ny, &in.ny, sizeof out.ny);
    std::memcpy(out.nz, &in.nz, sizeof out.nz);
    std::memcpy(out.valid, &in.valid, sizeof out.valid);
}

/// The neighbours of one row: positions, and 1 for a neighbour / 0 for a fan start.
struct Row {
    Lanes8 x, y, z, open;
};

/// General row, portable: scalar loads. The open flag without a branch (it would mispredict).
inline void gather_row(const float* positions, const std::uint32_t* entries, Row& row) {
    for (int l = 0; l < frame_lanes; ++l) {
        const std::uint32_t entry = entries[l];
        const float* q = positions + 3 * std::size_t(entry & ~fan_start_bit);
        row.x[l] = q[0];
        row.y[l] = q[1];
        row.z[l] = q[2];
        const std::uint32_t one_or_zero = ((entry >> 31) - 1u) & 0x3f800000u;
        float open = 0.0f;  // a vector element has no address under clang: copy through a float
        std::memcpy(&open, &one_or_zero, sizeof(float));
        row.open[l] = open;
    }
}

/// The positions of lanes first_vertex + l, clamped to last_vertex (portable loads).
inline void own_positions(const float* positions, std::size_t first_vertex, std::size_t last_vertex,
                          Row& own) {
    float x[frame_lanes], y[frame_lanes], z[frame_lanes];
    for (int l = 0; l < frame_lanes; ++l) {
        const std::size_t v = first_vertex + std::size_t(l) < last_vertex
                                  ? first_vertex + std::size_t(l)
                                  : last_vertex;
        x[l] = positions[3 * v];
        y[l] = positions[3 * v + 1];
        z[l] = positions[3 * v + 2];
    }
    std::memcpy(&own.x, x, sizeof x);
    std::memcpy(&own.y, y, sizeof y);
    std::memcpy(&own.z, z, sizeof z);
}

/// For each lane l (vertex first_vertex + l, clamped to last_vertex): n along
/// Σ (p_i − p_v) × (p_{i+1} − p_v) over consecutive neighbours of each fan (the area-weighted
/// normal), t along the edge to the first neighbour made orthogonal to n, b = n × t. A lane is
/// invalid when its fans have no area or that edge is parallel to n. positions: #V×3.
/// own(row) fills the lanes' own positions (see own_positions); gather(j, row) fills slot j's
/// neighbours; inverse_sqrt(x, out) sets out = 1/√x per lane,
/// correctly rounded (std::sqrt does not vectorise while it may set errno; we keep
/// -fmath-errno). Vectors go by reference: passing 32-byte vectors by value would change the
/// ABI between the AVX and the portable code.
template <class Own, class Gather, class InverseSqrt>
inline void block_frames(std::uint32_t slots, Frame8& f, Own own, Gather gather,
                         InverseSqrt inverse_sqrt) {
    Row p;
    own(p);
    const Lanes8 px = p.x, py = p.y, pz = p.z;
    Lanes8 nx{}, ny{}, nz{}, ux{}, uy{}, uz{}, ex{}, ey{}, ez{};
    for (std::uint32_t j = 0; j < slots; ++j) {
        Row q;
        gather(j, q);
        const Lanes8 vx = q.x - px, vy = q.y - py, vz = q.z - pz;
        nx += q.open * (uy * vz - uz * vy);
        ny += q.open * (uz * vx - ux * vz);
        nz += q.open * (ux * vy - uy * vx);
        ux = vx;
        uy = vy;
        uz = vz;
        if (j == 0) {
            ex = vx;
            ey = vy;
            ez = vz;
        }
    }
    // One square root and one division per axis. An invalid lane computes garbage (inf, NaN)
    // that the caller does not use.
    const Lanes8 n_squared = nx * nx + ny * ny + nz * nz;
    Lanes8 n_scale;
    inverse_sqrt(n_squared, n_scale);
    const Lanes8 mx = nx * n_scale, my = ny * n_scale, mz = nz * n_scale;
    const Lanes8 along = ex * mx + ey * my + ez * mz;
    const Lanes8 tx = ex - along * mx, ty = ey - along * my, tz = ez - along * mz;
    const Lanes8 t_squared = tx * tx + ty * ty + tz * tz;
    const Lanes8 e_squared = ex * ex + ey * ey + ez * ez;
    const Mask8 valid = (n_squared > 0.0f) & (t_squared > 1e-12f * e_squared);
    Lanes8 t_scale;
    inverse_sqrt(t_squared, t_scale);
    const Lanes8 sx = tx * t_scale, sy = ty * t_scale, sz = tz * t_scale;
    set_frame(f, sx, sy, sz, mx, my, mz, valid);
}

/// The four-neighbour stencil of a regular vertex (one closed fan of an even number of
/// neighbours, two of its chords through the vertex chosen at bind time): rows 0..3 hold every
/// lane's neighbours a, b, c, d; t along the chord a − b, n along (a − b) × (c − d), b = n × t.
/// One cross product from four rows instead of one per fan entry; the chord is orthogonal to n
/// by construction, so it needs no projection. A lane is invalid when the chords are (nearly)
/// parallel. chord(j, row) fills row.x, .y, .z with row 2j's neighbours minus row 2j + 1's (the
/// caller may subtract before it de-interleaves: the same element-wise differences);
/// inverse_sqrt as for block_frames.
template <class Chord, class InverseSqrt>
inline void stencil_frames(Frame8& f, Chord chord, InverseSqrt inverse_sqrt) {
    Row e, g;
    chord(0, e);
    chord(1, g);
    const Lanes8 ex = e.x, ey = e.y, ez = e.z;
    const Lanes8 gx = g.x, gy = g.y, gz = g.z;
    const Lanes8 nx = ey * gz - ez * gy, ny = ez * gx - ex * gz, nz = ex * gy - ey * gx;
    const Lanes8 n_squared = nx * nx + ny * ny + nz * nz;
    const Lanes8 e_squared = ex * ex + ey * ey + ez * ez;
    const Lanes8 g_squared = gx * gx + gy * gy + gz * gz;
    // |n|² = |e|²|g|² sin²: invalid below a sine of 1e-6 (and for no area at all).
    const Mask8 valid = (n_squared > 0.0f) & (n_squared > 1e-12f * (e_squared * g_squared));
    Lanes8 n_scale, e_scale;
    inverse_sqrt(n_squared, n_scale);
    inverse_sqrt(e_squared, e_scale);
    const Lanes8 mx = nx * n_scale, my = ny * n_scale, mz = nz * n_scale;
    const Lanes8 sx = ex * e_scale, sy = ey * e_scale, sz = ez * e_scale;
    set_frame(f, sx, sy, sz, mx, my, mz, valid);
}

/// The frames of the frame_lanes vertices of one block (defined in deform_job.cpp, with the
/// deformer's own code: at rest the deformer finds exactly these). slots: the row count, with
/// uniform_block_bit for a uniform block and stencil_block_bit for a stencil block (four rows,
/// entries without fan_start_bit). AVX2 when the processor has it (checked once), else SSE: the
/// same operations per lane, hence the same bits. positions: #V×3, vertex_count ≥ 1 and
/// 3·vertex_count < 2³¹.
void surface_frames(const float* positions, const std::uint32_t* entries, std::uint32_t slots,
                    std::size_t first_vertex, std::size_t vertex_count, FrameBlock& frames);

}  // namespace treecage::detail
