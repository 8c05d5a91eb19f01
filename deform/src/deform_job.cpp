#include "treecage/deform/deform_job.hpp"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>

#include "fan_normal.hpp"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define TREECAGE_X86 1
#endif

namespace treecage {
namespace detail {
namespace {

// out[3l..3l+2] = (x[l], y[l], z[l]) for the 8 lanes: with streaming stores (out 16-byte
// aligned) or plain unaligned ones.
template <bool streaming>
inline void store_interleaved(const float* x, const float* y, const float* z, float* out) {
#if defined(__SSE2__)
    const auto store = [](float* to, __m128 v) {
        if constexpr (streaming)
            _mm_stream_ps(to, v);
        else
            _mm_storeu_ps(to, v);
    };
    for (int h = 0; h < frame_lanes; h += 4) {
        const __m128 vx = _mm_loadu_ps(x + h), vy = _mm_loadu_ps(y + h), vz = _mm_loadu_ps(z + h);
        const __m128 lo = _mm_unpacklo_ps(vx, vy);                                  // x0 y0 x1 y1
        const __m128 hi = _mm_unpackhi_ps(vx, vy);                                  // x2 y2 x3 y3
        const __m128 zx = _mm_shuffle_ps(vz, lo, _MM_SHUFFLE(2, 2, 0, 0));          // z0 z0 x1 x1
        const __m128 yz = _mm_shuffle_ps(lo, vz, _MM_SHUFFLE(1, 1, 3, 3));          // y1 y1 z1 z1
        const __m128 zx3 = _mm_shuffle_ps(vz, hi, _MM_SHUFFLE(2, 2, 2, 2));         // z2 z2 x3 x3
        const __m128 yz3 = _mm_shuffle_ps(hi, vz, _MM_SHUFFLE(3, 3, 3, 3));         // y3 y3 z3 z3
        store(out + 3 * h, _mm_shuffle_ps(lo, zx, _MM_SHUFFLE(2, 0, 1, 0)));        // x0 y0 z0 x1
        store(out + 3 * h + 4, _mm_shuffle_ps(yz, hi, _MM_SHUFFLE(1, 0, 2, 0)));    // y1 z1 x2 y2
        store(out + 3 * h + 8, _mm_shuffle_ps(zx3, yz3, _MM_SHUFFLE(2, 0, 2, 0)));  // z2 x3 y3 z3
    }
#else
    for (int l = 0; l < frame_lanes; ++l) {
        out[3 * l + 0] = x[l];
        out[3 * l + 1] = y[l];
        out[3 * l + 2] = z[l];
    }
#endif
}

void store_fence() {
#if defined(__SSE2__)
    _mm_sfence();
#endif
}

// 1/√x lane by lane, correctly rounded: SSE four at a time, or scalar.
inline void portable_inverse_sqrt(const Lanes8& x, Lanes8& result) {
    float in[frame_lanes], out[frame_lanes];
    std::memcpy(in, &x, sizeof in);
#if defined(__SSE2__)
    for (int l = 0; l < frame_lanes; l += 4)
        _mm_storeu_ps(out + l, _mm_div_ps(_mm_set1_ps(1.0f), _mm_sqrt_ps(_mm_loadu_ps(in + l))));
#else
    for (int l = 0; l < frame_lanes; ++l)
        out[l] = 1.0f / std::sqrt(in[l]);
#endif
    std::memcpy(&result, out, sizeof out);
}

void portable_frames(const float* positions, const std::uint32_t* entries, std::uint32_t slots,
                     std::size_t first_vertex, std::size_t vertex_count, FrameBlock& frames) {
    const bool uniform = slots & uniform_block_bit;
    const bool stencil = slots & stencil_block_bit;
    slots &= block_slot_mask;
    const auto own = [&](Row& row) {
        own_positions(positions, first_vertex, vertex_count - 1, row);
    };
    if (stencil && uniform)
        stencil_frames(
            frames,
            [&](std::uint32_t j, Row& row) {
                gather_uniform_row(positions, entries[j], first_vertex, row);
            },
            portable_inverse_sqrt);
    else if (stencil)
        stencil_frames(
            frames,
            [&](std::uint32_t j, Row& row) {
                gather_row(positions, entries + std::size_t(j) * frame_lanes, row);
            },
            portable_inverse_sqrt);
    else if (uniform)
        block_frames(
            slots, frames, own,
            [&](std::uint32_t j, Row& row) {
                gather_uniform_row(positions, entries[j], first_vertex, row);
            },
            portable_inverse_sqrt);
    else
        block_frames(
            slots, frames, own,
            [&](std::uint32_t j, Row& row) {
                gather_row(positions, entries + std::size_t(j) * frame_lanes, row);
            },
            portable_inverse_sqrt);
}

#if TREECAGE_X86
// AVX2: the same source compiled for AVX (no FMA: -ffp-contract=off holds here too), with the
// neighbours of a row loaded by hand.
__attribute__((target("avx2"))) inline void avx2_gather_row(const float* positions,
                                                            const std::uint32_t* entries,
                                                            Row& row) {
    // Each lane's point as x y z 0 by a masked load (it never reads past the array, which the
    // hardware gather would not either, but three gathers cost far more on common x86 cores),
    // then an 8×4 transpose.
    const __m128i xyz = _mm_setr_epi32(-1, -1, -1, 0);
    __m128 p[frame_lanes];
    for (int l = 0; l < frame_lanes; ++l)
        p[l] = _mm_maskload_ps(positions + 3 * std::size_t(entries[l] & ~fan_start_bit), xyz);
    const __m256 t0 = _mm256_insertf128_ps(_mm256_castps128_ps256(p[0]), p[4], 1);
    const __m256 t1 = _mm256_insertf128_ps(_mm256_castps128_ps256(p[1]), p[5], 1);
    const __m256 t2 = _mm256_insertf128_ps(_mm256_castps128_ps256(p[2]), p[6], 1);
    const __m256 t3 = _mm256_insertf128_ps(_mm256_castps128_ps256(p[3]), p[7], 1);
    const __m256 u0 = _mm256_unpacklo_ps(t0, t1);  // x0 x1 y0 y1 | x4 x5 y4 y5
    const __m256 u1 = _mm256_unpackhi_ps(t0, t1);  // z0 z1 0 0   | z4 z5 0 0
    const __m256 u2 = _mm256_unpacklo_ps(t2, t3);  // x2 x3 y2 y3 | x6 x7 y6 y7
    const __m256 u3 = _mm256_unpackhi_ps(t2, t3);  // z2 z3 0 0   | z6 z7 0 0
    const __m256 x = _mm256_shuffle_ps(u0, u2, 0x44);
    const __m256 y = _mm256_shuffle_ps(u0, u2, 0xee);
    const __m256 z = _mm256_shuffle_ps(u1, u3, 0x44);
    const __m256i entry = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(entries));
    const __m256i open =
        _mm256_and_si256(_mm256_sub_epi32(_mm256_srli_epi32(entry, 31), _mm256_set1_epi32(1)),
                         _mm256_set1_epi32(0x3f800000));
    std::memcpy(&row.x, &x, sizeof x);
    std::memcpy(&row.y, &y, sizeof y);
    std::memcpy(&row.z, &z, sizeof z);
    std::memcpy(&row.open, &open, sizeof open);
}

// Eight consecutive xyz points (24 floats at q) split into x, y and z: three loads, nine lane
// permutes, six blends, instead of 24 element inserts.
__attribute__((target("avx2"))) inline void avx2_load_points(const float* q, Row& row) {
    const __m256 r0 = _mm256_loadu_ps(q);       // x0 y0 z0 x1 y1 z1 x2 y2
    const __m256 r1 = _mm256_loadu_ps(q + 8);   // z2 x3 y3 z3 x4 y4 z4 x5
    const __m256 r2 = _mm256_loadu_ps(q + 16);  // y5 z5 x6 y6 z6 x7 y7 z7
    // Each coordinate takes lanes from r0, then r1, then r2 (the blend masks mark r1's, r2's).
    const __m256 x = _mm256_blend_ps(
        _mm256_blend_ps(_mm256_permutevar8x32_ps(r0, _mm256_setr_epi32(0, 3, 6, 0, 0, 0, 0, 0)),
                        _mm256_permutevar8x32_ps(r1, _mm256_setr_epi32(0, 0, 0, 1, 4, 7, 0, 0)),
                        0x38),
        _mm256_permutevar8x32_ps(r2, _mm256_setr_epi32(0, 0, 0, 0, 0, 0, 2, 5)), 0xc0);
    const __m256 y = _mm256_blend_ps(
        _mm256_blend_ps(_mm256_permutevar8x32_ps(r0, _mm256_setr_epi32(1, 4, 7, 0, 0, 0, 0, 0)),
                        _mm256_permutevar8x32_ps(r1, _mm256_setr_epi32(0, 0, 0, 2, 5, 0, 0, 0)),
                        0x18),
        _mm256_permutevar8x32_ps(r2, _mm256_setr_epi32(0, 0, 0, 0, 0, 0, 3, 6)), 0xe0);
    const __m256 z = _mm256_blend_ps(
        _mm256_blend_ps(_mm256_permutevar8x32_ps(r0, _mm256_setr_epi32(2, 5, 0, 0, 0, 0, 0, 0)),
                        _mm256_permutevar8x32_ps(r1, _mm256_setr_epi32(0, 0, 0, 3, 6, 0, 0, 0)),
                        0x1c),
        _mm256_permutevar8x32_ps(r2, _mm256_setr_epi32(0, 0, 0, 0, 0, 1, 4, 7)), 0xe0);
    std::memcpy(&row.x, &x, sizeof x);
    std::memcpy(&row.y, &y, sizeof y);
    std::memcpy(&row.z, &z, sizeof z);
}

__attribute__((target("avx2"), flatten)) void avx2_frames(
    const float* positions, const std::uint32_t* entries, std::uint32_t slots,
    std::size_t first_vertex, std::size_t vertex_count, FrameBlock& frames) {
    const auto inverse_sqrt = [](const Lanes8& x, Lanes8& result) __attribute__((target("avx2"))) {
        __m256 v;
        std::memcpy(&v, &x, sizeof v);
        v = _mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_sqrt_ps(v));
        std::memcpy(&result, &v, sizeof v);
    };
    const auto own = [&](Row & row) __attribute__((target("avx2"))) {
        if (first_vertex + frame_lanes <= vertex_count)
            avx2_load_points(positions + 3 * first_vertex, row);
        else
            own_positions(positions, first_vertex, vertex_count - 1, row);
    };
    const auto uniform_row = [&](std::uint32_t j, Row & row) __attribute__((target("avx2"))) {
        // Lane l's neighbour: vertex first_vertex + l + offset (see uniform_entry).
        const std::ptrdiff_t offset = std::int32_t(entries[j]) >> 1;
        avx2_load_points(positions + 3 * (std::ptrdiff_t(first_vertex) + offset), row);
        row.open = Lanes8{} + (entries[j] & 1u ? 0.0f : 1.0f);
    };
    const auto general_row = [&](std::uint32_t j, Row & row) __attribute__((target("avx2"))) {
        avx2_gather_row(positions, entries + std::size_t(j) * frame_lanes, row);
    };
    const bool uniform = slots & uniform_block_bit;
    const bool stencil = slots & stencil_block_bit;
    slots &= block_slot_mask;
    if (stencil && uniform)
        stencil_frames(frames, uniform_row, inverse_sqrt);
    else if (stencil)
        stencil_frames(frames, general_row, inverse_sqrt);
    else if (uniform)
        block_frames(slots, frames, own, uniform_row, inverse_sqrt);
    else
        block_frames(slots, frames, own, general_row, inverse_sqrt);
}
#endif

// ---- The deformer's per-block kernels: the same source for every instruction set (element-
// wise IEEE operations, no FMA), instantiated once for the baseline and once for AVX2.

// Vectors by reference only: returning one by value would change the ABI between the AVX and
// the baseline code.
inline void load8(const float* p, Lanes8& v) {
    std::memcpy(&v, p, sizeof v);
}

/// One weight block: x = rest + Σ_k w_k d_k for its `lanes` vertices, the chain's controls
/// broadcast and the weights one vector per row, summed in row order (the same bits on every
/// path). w: (width + 3) rows of frame_lanes floats; chain: width control indices.
inline void blend_block(const float* w, const std::uint32_t* chain, std::size_t width,
                        const float* controls, Lanes8& x, Lanes8& y, Lanes8& z) {
    Lanes8 ax{}, ay{}, az{}, wk;
    for (std::size_t k = 0; k < width; ++k) {
        const float* d = controls + 3 * std::size_t{chain[k]};
        load8(w + k * frame_lanes, wk);
        ax += wk * d[0];
        ay += wk * d[1];
        az += wk * d[2];
    }
    Lanes8 rx, ry, rz;
    load8(w + width * frame_lanes, rx);
    load8(w + (width + 1) * frame_lanes, ry);
    load8(w + (width + 2) * frame_lanes, rz);
    x = ax + rx;
    y = ay + ry;
    z = az + rz;
}

/// Positions of vertices [first, last) of one weight block whose lane 0 is vertex block_first.
inline void position_block(const float* w, const std::uint32_t* chain, std::size_t width,
                           const float* controls, std::size_t block_first, std::size_t first,
                           std::size_t last, float* positions) {
    Lanes8 x, y, z;
    blend_block(w, chain, width, controls, x, y, z);
    float xs[frame_lanes], ys[frame_lanes], zs[frame_lanes];
    std::memcpy(xs, &x, sizeof xs);
    std::memcpy(ys, &y, sizeof ys);
    std::memcpy(zs, &z, sizeof zs);
    if (first == block_first && last == block_first + frame_lanes) {
        store_interleaved<false>(xs, ys, zs, positions + 3 * first);
        return;
    }
    for (std::size_t v = first; v < last; ++v) {
        const std::size_t l = v - block_first;
        positions[3 * v + 0] = xs[l];
        positions[3 * v + 1] = ys[l];
        positions[3 * v + 2] = zs[l];
    }
}

/// One block's normals from its frames: the rest normal's coordinates (c: 3 × frame_lanes) in
/// the deformed frame. The frame turns with the surface, so the normal does (exactly, for a
/// rigid motion); frame and coordinates are orthonormal and unit, so the result is unit to
/// rounding. A lane without a frame holds its normal as it is. Streams the output past the
/// caches (the normals are never read back here) when `stream`, which needs out 16-byte
/// aligned and a whole block.
inline void turn_normals(const FrameBlock& f, const float* c, std::size_t lane_end, bool stream,
                         float* out) {
    Lanes8 c0, c1, c2, tx, ty, tz, bx, by, bz, nx, ny, nz;
    load8(c, c0);
    load8(c + frame_lanes, c1);
    load8(c + 2 * frame_lanes, c2);
    load8(f.tx, tx);
    load8(f.ty, ty);
    load8(f.tz, tz);
    load8(f.bx, bx);
    load8(f.by, by);
    load8(f.bz, bz);
    load8(f.nx, nx);
    load8(f.ny, ny);
    load8(f.nz, nz);
    Mask8 valid;
    std::memcpy(&valid, f.valid, sizeof valid);
    const Lanes8 fx = c0 * tx + c1 * bx + c2 * nx;
    const Lanes8 fy = c0 * ty + c1 * by + c2 * ny;
    const Lanes8 fz = c0 * tz + c1 * bz + c2 * nz;
    const Lanes8 x = valid != 0 ? fx : c0, y = valid != 0 ? fy : c1, z = valid != 0 ? fz : c2;
    float xs[frame_lanes], ys[frame_lanes], zs[frame_lanes];
    std::memcpy(xs, &x, sizeof xs);
    std::memcpy(ys, &y, sizeof ys);
    std::memcpy(zs, &z, sizeof zs);
    if (stream && lane_end == frame_lanes) {
        store_interleaved<true>(xs, ys, zs, out);
        return;
    }
    for (std::size_t l = 0; l < lane_end; ++l) {
        out[3 * l + 0] = xs[l];
        out[3 * l + 1] = ys[l];
        out[3 * l + 2] = zs[l];
    }
}

void portable_position_block(const float* w, const std::uint32_t* chain, std::size_t width,
                             const float* controls, std::size_t block_first, std::size_t first,
                             std::size_t last, float* positions) {
    position_block(w, chain, width, controls, block_first, first, last, positions);
}

void portable_normal_block(const float* positions, const std::uint32_t* entries,
                           std::uint32_t slots, std::size_t block, std::size_t vertex_count,
                           const float* coordinates, bool stream, float* normals) {
    FrameBlock frame;
    portable_frames(positions, entries, slots, block * frame_lanes, vertex_count, frame);
    turn_normals(frame, coordinates + 3 * frame_lanes * block,
                 std::min<std::size_t>(frame_lanes, vertex_count - block * frame_lanes), stream,
                 normals + 3 * frame_lanes * block);
}

#if TREECAGE_X86
__attribute__((target("avx2"), flatten)) void avx2_position_block(
    const float* w, const std::uint32_t* chain, std::size_t width, const float* controls,
    std::size_t block_first, std::size_t first, std::size_t last, float* positions) {
    position_block(w, chain, width, controls, block_first, first, last, positions);
}

__attribute__((target("avx2"), flatten)) void avx2_normal_block(
    const float* positions, const std::uint32_t* entries, std::uint32_t slots, std::size_t block,
    std::size_t vertex_count, const float* coordinates, bool stream, float* normals) {
    FrameBlock frame;
    avx2_frames(positions, entries, slots, block * frame_lanes, vertex_count, frame);
    turn_normals(frame, coordinates + 3 * frame_lanes * block,
                 std::min<std::size_t>(frame_lanes, vertex_count - block * frame_lanes), stream,
                 normals + 3 * frame_lanes * block);
}
#endif

using PositionBlock = void (*)(const float*, const std::uint32_t*, std::size_t, const float*,
                               std::size_t, std::size_t, std::size_t, float*);
using NormalBlock = void (*)(const float*, const std::uint32_t*, std::uint32_t, std::size_t,
                             std::size_t, const float*, bool, float*);

}  // namespace

/// The deformer's kernels for this processor, chosen once: AVX2 when it has it, else the
/// baseline (SSE2 on x86-64). The same bits either way.
struct DeformKernels {
    PositionBlock position_block;
    NormalBlock normal_block;
};

DeformKernels deform_kernels() {
#if TREECAGE_X86
    static const bool has_avx2 = __builtin_cpu_supports("avx2");
    if (has_avx2) return {avx2_position_block, avx2_normal_block};
#endif
    return {portable_position_block, portable_normal_block};
}

void surface_frames(const float* positions, const std::uint32_t* entries, std::uint32_t slots,
                    std::size_t first_vertex, std::size_t vertex_count, FrameBlock& frames) {
#if TREECAGE_X86
    static const bool has_avx2 = __builtin_cpu_supports("avx2");
    if (has_avx2) return avx2_frames(positions, entries, slots, first_vertex, vertex_count, frames);
#endif
    portable_frames(positions, entries, slots, first_vertex, vertex_count, frames);
}

}  // namespace detail

namespace {

constexpr std::size_t lanes = Binding::lanes;
static_assert(lanes == detail::frame_lanes);

bool overlap(std::span<const float> a, std::span<const float> b) {
    if (a.empty() || b.empty()) return false;
    return a.data() < b.data() + b.size() && b.data() < a.data() + a.size();
}

}  // namespace

Status DeformJob::Validate() const {
    if (binding == nullptr) return Error{"deform job: no binding"};
    const std::size_t control_floats = 3 * binding->control_count();
    const std::size_t vertex_floats = 3 * binding->vertex_count();
    if (controls.size() != control_floats)
        return Error{"deform job: controls has " + std::to_string(controls.size()) +
                     " floats, the binding needs " + std::to_string(control_floats) + " (" +
                     std::to_string(binding->control_count()) + " cage vertices × 3)"};
    if (positions.size() != vertex_floats)
        return Error{"deform job: positions has " + std::to_string(positions.size()) +
                     " floats, the binding needs " + std::to_string(vertex_floats) + " (" +
                     std::to_string(binding->vertex_count()) + " vertices × 3)"};
    if (!normals.empty() && normals.size() != vertex_floats)
        return Error{"deform job: normals has " + std::to_string(normals.size()) +
                     " floats; it must be empty or " + std::to_string(vertex_floats)};
    if (overlap(controls, positions) || overlap(controls, normals) || overlap(positions, normals))
        return Error{"deform job: controls, positions and normals must not overlap"};
    for (std::size_t i = 0; i < controls.size(); ++i)
        if (!std::isfinite(controls[i])) {
            const std::size_t k = i / 3;
            std::size_t cage = 0;
            while (cage + 1 < binding->cage_count() &&
                   binding->cages()[cage + 1].first_control <= k)
                ++cage;
            return Error{"deform job: control of cage " + std::to_string(cage) + ", vertex " +
                         std::to_string(k - binding->cages()[cage].first_control) + " (control " +
                         std::to_string(k) + ") is NaN or infinite"};
        }
    return ok_status();
}

namespace {

// Vertices [next, limit) of one chunk, position blocks computed on demand in vertex order.
// Run: Binding::Run (private to the binding; its friend DeformJob names it).
template <class Run, std::uint32_t no_chain>
class PositionCursor {
public:
    PositionCursor(const Run* runs, std::size_t run_count, const float* weights,
                   const std::uint32_t* chain_offsets, const std::uint32_t* chain_controls,
                   const float* controls, float* positions, detail::PositionBlock kernel)
        : runs_(runs),
          run_count_(run_count),
          weights_(weights),
          chain_offsets_(chain_offsets),
          chain_controls_(chain_controls),
          controls_(controls),
          positions_(positions),
          kernel_(kernel) {}

    /// Starts a chunk: nothing computed in [first, last) yet.
    void start(std::size_t first, std::size_t last) {
        next_ = first;
        limit_ = last;
        run_ = static_cast<std::size_t>(
            std::upper_bound(runs_, runs_ + run_count_, first,
                             [](std::size_t v, const Run& run) { return v < run.first_vertex; }) -
            runs_);
        run_ = run_ == 0 ? 0 : run_ - 1;
    }

    /// Computes the positions of the chunk's vertices up to at least `to` (whole weight blocks,
    /// clipped to the chunk).
    void advance_to(std::size_t to) {
        to = std::min(to, limit_);
        while (next_ < to) {
            while (runs_[run_].first_vertex + runs_[run_].vertex_count <= next_)
                ++run_;
            const Run& run = runs_[run_];
            const std::uint32_t* chain = nullptr;
            std::size_t width = 0;
            if (run.chain != no_chain) {
                chain = chain_controls_ + chain_offsets_[run.chain];
                width = chain_offsets_[run.chain + 1] - chain_offsets_[run.chain];
            }
            const std::size_t block = (next_ - run.first_vertex) / lanes;
            const std::size_t block_first = run.first_vertex + block * lanes;
            const std::size_t end = std::min(
                {block_first + lanes, run.first_vertex + std::size_t{run.vertex_count}, limit_});
            kernel_(weights_ + run.weight_offset + block * (width + 3) * lanes, chain, width,
                    controls_, block_first, next_, end, positions_);
            next_ = end;
        }
    }

private:
    const Run* runs_;
    std::size_t run_count_;
    const float* weights_;
    const std::uint32_t* chain_offsets_;
    const std::uint32_t* chain_controls_;
    const float* controls_;
    float* positions_;
    detail::PositionBlock kernel_;
    std::size_t run_ = 0, next_ = 0, limit_ = 0;
};

}  // namespace

Status DeformJob::Run() const {
    if (Status s = Validate(); !s) return s;
    const Binding& b = *binding;
    const std::size_t vertex_count = b.vertex_count_;
    float* const out_positions = positions.data();
    float* const out_normals = normals.empty() ? nullptr : normals.data();
    const detail::DeformKernels kernels = detail::deform_kernels();
    // Automatic: a small mesh deforms faster on one thread than a team takes to wake.
    const int thread_count = threads > 0            ? threads
                             : vertex_count < 32768 ? 1
                                                    : omp_get_max_threads();
    const std::size_t block_count = (vertex_count + lanes - 1) / lanes;
    constexpr std::size_t chunk_blocks = detail::deform_chunk_blocks;
    const std::size_t chunk_count = (block_count + chunk_blocks - 1) / chunk_blocks;
    const std::uint32_t* const block_offsets = b.normal_block_offsets_.data();
    const std::uint32_t* const block_slots = b.normal_block_slots_.data();
    const std::uint32_t* const fans = b.fan_entries_.data();
    const float* const coordinates = b.normal_coordinates_.data();
    const std::uint32_t* const reach = b.normal_block_reach_.data();
    // The normals are never read back here: write them past the caches (no read for ownership,
    // 12 B per vertex less traffic) when the output is 16-byte aligned.
    const bool stream = reinterpret_cast<std::uintptr_t>(out_normals) % 16 == 0;
    // Chunks of whole blocks go to whichever thread is free (a core taken by other work does not
    // hold the frame up). In a chunk, positions and normals are interleaved: a block's normals
    // are computed as soon as the positions it reads are, while they are still in the cache,
    // and the frame arithmetic overlaps the streaming of the weights. A block that reads
    // another chunk's positions waits for the barrier. Every vertex's arithmetic is the same
    // whoever computes it and when, so the bits do not depend on the threads.
    std::atomic<std::size_t> next_chunk{0}, next_late_chunk{0};
    const auto normal_block = [&](std::size_t block) {
        kernels.normal_block(out_positions, fans + block_offsets[block], block_slots[block], block,
                             vertex_count, coordinates, stream, out_normals);
    };

#pragma omp parallel num_threads(thread_count)
    {
        PositionCursor<Binding::Run, Binding::no_chain> cursor(
            b.runs_.data(), b.runs_.size(), b.weights_.data(), b.chain_offsets_.data(),
            b.chain_controls_.data(), controls.data(), out_positions, kernels.position_block);
        for (;;) {
            const std::size_t chunk = next_chunk.fetch_add(1, std::memory_order_relaxed);
            if (chunk >= chunk_count) break;
            const std::size_t first_block = chunk * chunk_blocks;
            const std::size_t end_block = std::min(block_count, first_block + chunk_blocks);
            const std::size_t first = first_block * lanes;
            const std::size_t last = std::min(vertex_count, end_block * lanes);
            cursor.start(first, last);
            if (out_normals != nullptr)
                for (std::size_t block = first_block; block < end_block; ++block) {
                    if (reach[block] == detail::foreign_reach) continue;
                    cursor.advance_to(block * lanes + reach[block] + 1);
                    normal_block(block);
                }
            cursor.advance_to(last);
        }
        if (out_normals != nullptr) {
            // The blocks that read another chunk's positions, once every position is in place.
#pragma omp barrier
            for (;;) {
                const std::size_t chunk = next_late_chunk.fetch_add(1, std::memory_order_relaxed);
                if (chunk >= chunk_count) break;
                const std::size_t first_block = chunk * chunk_blocks;
                const std::size_t end_block = std::min(block_count, first_block + chunk_blocks);
                for (std::size_t block = first_block; block < end_block; ++block)
                    if (reach[block] == detail::foreign_reach) normal_block(block);
            }
            // Streaming stores are weakly ordered: finish them before the team disbands.
            if (stream) detail::store_fence();
        }
    }
    return ok_status();
}

}  // namespace treecage
