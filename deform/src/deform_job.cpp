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

// Vectors by reference only: returning one by value would change the ABI between the AVX and
// the baseline code.
inline void load8(const float* p, Lanes8& v) {
    std::memcpy(&v, p, sizeof v);
}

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

// ---- The two instruction sets. They differ in how data moves (loads, gathers, interleaving
// stores) and in nothing else: the arithmetic (fan_normal.hpp's frames, blend_block, turn_block
// below) is one source compiled for each, element-wise IEEE operations without FMA, so both
// give every lane the same bits.

/// The baseline build (SSE2 on x86-64).
struct PortableIsa {
    /// Eight consecutive xyz points (24 floats at q) split into x, y and z.
    static void load_points(const float* q, Row& row) {
        float x[frame_lanes], y[frame_lanes], z[frame_lanes];
        for (int l = 0; l < frame_lanes; ++l) {
            x[l] = q[3 * l];
            y[l] = q[3 * l + 1];
            z[l] = q[3 * l + 2];
        }
        std::memcpy(&row.x, x, sizeof x);
        std::memcpy(&row.y, y, sizeof y);
        std::memcpy(&row.z, z, sizeof z);
    }
    /// load_points(a) − load_points(b), coordinate by coordinate.
    static void load_chord(const float* a, const float* b, Row& row) {
        Row rb;
        load_points(a, row);
        load_points(b, rb);
        row.x -= rb.x;
        row.y -= rb.y;
        row.z -= rb.z;
    }
    static void gather_row(const float* positions, const std::uint32_t* entries, Row& row) {
        detail::gather_row(positions, entries, row);
    }
    /// gather_row(a) − gather_row(b), coordinate by coordinate (no open flags).
    static void gather_chord(const float* positions, const std::uint32_t* a, const std::uint32_t* b,
                             Row& row) {
        Row rb;
        gather_row(positions, a, row);
        gather_row(positions, b, rb);
        row.x -= rb.x;
        row.y -= rb.y;
        row.z -= rb.z;
    }
    /// 1/√x lane by lane, correctly rounded: SSE four at a time, or scalar.
    static void inverse_sqrt(const Lanes8& x, Lanes8& result) {
        float in[frame_lanes], out[frame_lanes];
        std::memcpy(in, &x, sizeof in);
#if defined(__SSE2__)
        for (int l = 0; l < frame_lanes; l += 4)
            _mm_storeu_ps(out + l,
                          _mm_div_ps(_mm_set1_ps(1.0f), _mm_sqrt_ps(_mm_loadu_ps(in + l))));
#else
        for (int l = 0; l < frame_lanes; ++l)
            out[l] = 1.0f / std::sqrt(in[l]);
#endif
        std::memcpy(&result, out, sizeof out);
    }
    /// out[3l..3l+2] = (x[l], y[l], z[l]); streaming needs out 16-byte aligned.
    template <bool streaming>
    static void store_points(const Lanes8& x, const Lanes8& y, const Lanes8& z, float* out) {
        float xs[frame_lanes], ys[frame_lanes], zs[frame_lanes];
        std::memcpy(xs, &x, sizeof xs);
        std::memcpy(ys, &y, sizeof ys);
        std::memcpy(zs, &z, sizeof zs);
        store_interleaved<streaming>(xs, ys, zs, out);
    }
};

#if TREECAGE_X86
/// AVX2 (no FMA: -ffp-contract=off holds here too), with the data moved by hand.
struct Avx2Isa {
    // Eight consecutive xyz points (24 floats at q) split into x, y and z: three loads, nine
    // lane permutes, six blends, instead of 24 element inserts.
    __attribute__((target("avx2"))) static void load_points(const float* q, Row& row) {
        deinterleave(_mm256_loadu_ps(q), _mm256_loadu_ps(q + 8), _mm256_loadu_ps(q + 16), row);
    }

    // load_points(a) − load_points(b): subtracted before the de-interleaving (the same
    // element-wise differences), so one de-interleaving for two rows.
    __attribute__((target("avx2"))) static void load_chord(const float* a, const float* b,
                                                           Row& row) {
        deinterleave(_mm256_sub_ps(_mm256_loadu_ps(a), _mm256_loadu_ps(b)),
                     _mm256_sub_ps(_mm256_loadu_ps(a + 8), _mm256_loadu_ps(b + 8)),
                     _mm256_sub_ps(_mm256_loadu_ps(a + 16), _mm256_loadu_ps(b + 16)), row);
    }

    // r0 = x0 y0 z0 x1 y1 z1 x2 y2, r1 = z2 x3 y3 z3 x4 y4 z4 x5, r2 = y5 z5 x6 y6 z6 x7 y7 z7
    // split into x, y and z.
    __attribute__((target("avx2"))) static void deinterleave(__m256 r0, __m256 r1, __m256 r2,
                                                             Row& row) {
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

    // Each lane's point as x y z 0 by a masked load (it never reads past the array, which the
    // hardware gather would not either, but three gathers cost far more on common x86 cores):
    // lanes l and l + 4 in one register.
    __attribute__((target("avx2"))) static __m256 gather_pair(const float* positions,
                                                              const std::uint32_t* entries, int l) {
        const __m128i xyz = _mm_setr_epi32(-1, -1, -1, 0);
        const auto point = [&](int lane) __attribute__((target("avx2"))) {
            return _mm_maskload_ps(positions + 3 * std::size_t(entries[lane] & ~fan_start_bit),
                                   xyz);
        };
        return _mm256_insertf128_ps(_mm256_castps128_ps256(point(l)), point(l + 4), 1);
    }

    // Lane pairs (l, l + 4) as x y z 0 | x y z 0, l = 0..3, transposed to x, y, z.
    __attribute__((target("avx2"))) static void transpose(__m256 t0, __m256 t1, __m256 t2,
                                                          __m256 t3, Row& row) {
        const __m256 u0 = _mm256_unpacklo_ps(t0, t1);  // x0 x1 y0 y1 | x4 x5 y4 y5
        const __m256 u1 = _mm256_unpackhi_ps(t0, t1);  // z0 z1 0 0   | z4 z5 0 0
        const __m256 u2 = _mm256_unpacklo_ps(t2, t3);  // x2 x3 y2 y3 | x6 x7 y6 y7
        const __m256 u3 = _mm256_unpackhi_ps(t2, t3);  // z2 z3 0 0   | z6 z7 0 0
        const __m256 x = _mm256_shuffle_ps(u0, u2, 0x44);
        const __m256 y = _mm256_shuffle_ps(u0, u2, 0xee);
        const __m256 z = _mm256_shuffle_ps(u1, u3, 0x44);
        std::memcpy(&row.x, &x, sizeof x);
        std::memcpy(&row.y, &y, sizeof y);
        std::memcpy(&row.z, &z, sizeof z);
    }

    __attribute__((target("avx2"))) static void gather_row(const float* positions,
                                                           const std::uint32_t* entries, Row& row) {
        transpose(gather_pair(positions, entries, 0), gather_pair(positions, entries, 1),
                  gather_pair(positions, entries, 2), gather_pair(positions, entries, 3), row);
        const __m256i entry = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(entries));
        const __m256i open =
            _mm256_and_si256(_mm256_sub_epi32(_mm256_srli_epi32(entry, 31), _mm256_set1_epi32(1)),
                             _mm256_set1_epi32(0x3f800000));
        std::memcpy(&row.open, &open, sizeof open);
    }

    // gather_row(a) − gather_row(b): subtracted before the transpose (the same element-wise
    // differences), so one transpose for two rows.
    __attribute__((target("avx2"))) static void gather_chord(const float* positions,
                                                             const std::uint32_t* a,
                                                             const std::uint32_t* b, Row& row) {
        const auto difference = [&](int l) __attribute__((target("avx2"))) {
            return _mm256_sub_ps(gather_pair(positions, a, l), gather_pair(positions, b, l));
        };
        transpose(difference(0), difference(1), difference(2), difference(3), row);
    }

    __attribute__((target("avx2"))) static void inverse_sqrt(const Lanes8& x, Lanes8& result) {
        __m256 v;
        std::memcpy(&v, &x, sizeof v);
        v = _mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_sqrt_ps(v));
        std::memcpy(&result, &v, sizeof v);
    }

    // The inverse of load_points in registers: nine permutes, six blends, three stores (two
    // 16-byte halves each when out is 16- but not 32-byte aligned and streaming).
    template <bool streaming>
    __attribute__((target("avx2"))) static void store_points(const Lanes8& xv, const Lanes8& yv,
                                                             const Lanes8& zv, float* out) {
        __m256 x, y, z;
        std::memcpy(&x, &xv, sizeof x);
        std::memcpy(&y, &yv, sizeof y);
        std::memcpy(&z, &zv, sizeof z);
        // x0 y0 z0 x1 y1 z1 x2 y2 | z2 x3 y3 z3 x4 y4 z4 x5 | y5 z5 x6 y6 z6 x7 y7 z7
        const __m256 o0 = _mm256_blend_ps(
            _mm256_blend_ps(_mm256_permutevar8x32_ps(x, _mm256_setr_epi32(0, 0, 0, 1, 0, 0, 2, 0)),
                            _mm256_permutevar8x32_ps(y, _mm256_setr_epi32(0, 0, 0, 0, 1, 0, 0, 2)),
                            0x92),
            _mm256_permutevar8x32_ps(z, _mm256_setr_epi32(0, 0, 0, 0, 0, 1, 0, 0)), 0x24);
        const __m256 o1 = _mm256_blend_ps(
            _mm256_blend_ps(_mm256_permutevar8x32_ps(x, _mm256_setr_epi32(0, 3, 0, 0, 4, 0, 0, 5)),
                            _mm256_permutevar8x32_ps(y, _mm256_setr_epi32(0, 0, 3, 0, 0, 4, 0, 0)),
                            0x24),
            _mm256_permutevar8x32_ps(z, _mm256_setr_epi32(2, 0, 0, 3, 0, 0, 4, 0)), 0x49);
        const __m256 o2 = _mm256_blend_ps(
            _mm256_blend_ps(_mm256_permutevar8x32_ps(x, _mm256_setr_epi32(0, 0, 6, 0, 0, 7, 0, 0)),
                            _mm256_permutevar8x32_ps(y, _mm256_setr_epi32(5, 0, 0, 6, 0, 0, 7, 0)),
                            0x49),
            _mm256_permutevar8x32_ps(z, _mm256_setr_epi32(0, 5, 0, 0, 6, 0, 0, 7)), 0x92);
        if constexpr (!streaming) {
            _mm256_storeu_ps(out, o0);
            _mm256_storeu_ps(out + 8, o1);
            _mm256_storeu_ps(out + 16, o2);
        } else if (reinterpret_cast<std::uintptr_t>(out) % 32 == 0) {
            _mm256_stream_ps(out, o0);
            _mm256_stream_ps(out + 8, o1);
            _mm256_stream_ps(out + 16, o2);
        } else {
            _mm_stream_ps(out, _mm256_castps256_ps128(o0));
            _mm_stream_ps(out + 4, _mm256_extractf128_ps(o0, 1));
            _mm_stream_ps(out + 8, _mm256_castps256_ps128(o1));
            _mm_stream_ps(out + 12, _mm256_extractf128_ps(o1, 1));
            _mm_stream_ps(out + 16, _mm256_castps256_ps128(o2));
            _mm_stream_ps(out + 20, _mm256_extractf128_ps(o2, 1));
        }
    }
};
#endif

/// The frames of block `first_vertex / frame_lanes` from the #V×3 positions (entries and slots
/// as for surface_frames): the one function for the binding's rest frames and the deformer's.
template <class Isa>
inline void block_frames_of(const float* positions, const std::uint32_t* entries,
                            std::uint32_t slots, std::size_t first_vertex, std::size_t vertex_count,
                            Frame8& f) {
    const bool uniform = slots & uniform_block_bit;
    const bool stencil = slots & stencil_block_bit;
    slots &= block_slot_mask;
    const auto own = [&](Row& row) {
        if (first_vertex + frame_lanes <= vertex_count)
            Isa::load_points(positions + 3 * first_vertex, row);
        else
            own_positions(positions, first_vertex, vertex_count - 1, row);
    };
    const auto uniform_row = [&](std::uint32_t j, Row& row) {
        // Lane l's neighbour: vertex first_vertex + l + offset (see uniform_entry).
        const std::ptrdiff_t offset = std::int32_t(entries[j]) >> 1;
        Isa::load_points(positions + 3 * (std::ptrdiff_t(first_vertex) + offset), row);
        row.open = Lanes8{} + (entries[j] & 1u ? 0.0f : 1.0f);
    };
    const auto general_row = [&](std::uint32_t j, Row& row) {
        Isa::gather_row(positions, entries + std::size_t(j) * frame_lanes, row);
    };
    // The stencil's chords: row 2j's neighbours minus row 2j + 1's.
    const auto uniform_chord = [&](std::uint32_t j, Row& row) {
        const auto at = [&](std::uint32_t k) {
            return positions + 3 * (std::ptrdiff_t(first_vertex) + (std::int32_t(entries[k]) >> 1));
        };
        Isa::load_chord(at(2 * j), at(2 * j + 1), row);
    };
    const auto general_chord = [&](std::uint32_t j, Row& row) {
        Isa::gather_chord(positions, entries + std::size_t(2 * j) * frame_lanes,
                          entries + std::size_t(2 * j + 1) * frame_lanes, row);
    };
    const auto inverse_sqrt = [](const Lanes8& x, Lanes8& result) { Isa::inverse_sqrt(x, result); };
    if (stencil && uniform)
        stencil_frames(f, uniform_chord, inverse_sqrt);
    else if (stencil)
        stencil_frames(f, general_chord, inverse_sqrt);
    else if (uniform)
        block_frames(slots, f, own, uniform_row, inverse_sqrt);
    else
        block_frames(slots, f, own, general_row, inverse_sqrt);
}

/// One block's normals from its frames: the rest normal's coordinates (c: 3 × frame_lanes) in
/// the deformed frame. The frame turns with the surface, so the normal does (exactly, for a
/// rigid motion); frame and coordinates are orthonormal and unit, so the result is unit to
/// rounding. A lane without a frame holds its normal as it is.
inline void turn_block(const Frame8& f, const float* c, Lanes8& x, Lanes8& y, Lanes8& z) {
    Lanes8 c0, c1, c2;
    load8(c, c0);
    load8(c + frame_lanes, c1);
    load8(c + 2 * frame_lanes, c2);
    const Lanes8 fx = c0 * f.tx + c1 * f.bx + c2 * f.nx;
    const Lanes8 fy = c0 * f.ty + c1 * f.by + c2 * f.ny;
    const Lanes8 fz = c0 * f.tz + c1 * f.bz + c2 * f.nz;
    x = f.valid != 0 ? fx : c0;
    y = f.valid != 0 ? fy : c1;
    z = f.valid != 0 ? fz : c2;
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

/// The frames of one block for the binding (the rest frames), from the #V×3 positions: the
/// deformer's own code, so at rest it finds exactly these.
template <class Isa>
inline void positions_frames(const float* positions, const std::uint32_t* entries,
                             std::uint32_t slots, std::size_t first_vertex,
                             std::size_t vertex_count, FrameBlock& frames) {
    Frame8 f;
    block_frames_of<Isa>(positions, entries, slots, first_vertex, vertex_count, f);
    store_frames(f, frames);
}

void portable_surface_frames(const float* positions, const std::uint32_t* entries,
                             std::uint32_t slots, std::size_t first_vertex,
                             std::size_t vertex_count, FrameBlock& frames) {
    positions_frames<PortableIsa>(positions, entries, slots, first_vertex, vertex_count, frames);
}
#if TREECAGE_X86
__attribute__((target("avx2"), flatten)) void avx2_surface_frames(
    const float* positions, const std::uint32_t* entries, std::uint32_t slots,
    std::size_t first_vertex, std::size_t vertex_count, FrameBlock& frames) {
    positions_frames<Avx2Isa>(positions, entries, slots, first_vertex, vertex_count, frames);
}
#endif

bool has_avx2() {
#if TREECAGE_X86
    static const bool avx2 = __builtin_cpu_supports("avx2");
    return avx2;
#else
    return false;
#endif
}
}  // namespace

void surface_frames(const float* positions, const std::uint32_t* entries, std::uint32_t slots,
                    std::size_t first_vertex, std::size_t vertex_count, FrameBlock& frames) {
#if TREECAGE_X86
    if (has_avx2())
        return avx2_surface_frames(positions, entries, slots, first_vertex, vertex_count, frames);
#endif
    portable_surface_frames(positions, entries, slots, first_vertex, vertex_count, frames);
}

namespace {

// ---- A frame's work, chunk by chunk.

/// Everything a frame reads and writes. Run: Binding::Run (private to the binding; its friend
/// DeformJob names it).
template <class Run>
struct FrameWork {
    const Run* runs;
    std::size_t run_count;
    std::uint32_t no_chain;
    const float* weights;
    const std::uint32_t* chain_offsets;
    const std::uint32_t* chain_controls;
    const float* controls;
    float* positions;  // #V×3 out
    std::size_t vertex_count;
    // Normals (normals null for none): see Binding's normal_* members.
    float* normals;  // #V×3 out
    const std::uint32_t* block_offsets;
    const std::uint32_t* block_slots;
    const std::uint32_t* fans;
    const float* coordinates;
    const std::uint32_t* reach;
    bool stream;  // normals 16-byte aligned: streaming stores
    bool late;    // every block's normals after all positions (DeformPath::reference)
};

/// The normals of one block, written to the output.
template <class Isa, class Run>
inline void normal_block(const FrameWork<Run>& work, std::size_t block) {
    const std::size_t first_vertex = block * frame_lanes;
    Frame8 f;
    block_frames_of<Isa>(work.positions, work.fans + work.block_offsets[block],
                         work.block_slots[block], first_vertex, work.vertex_count, f);
    Lanes8 x, y, z;
    turn_block(f, work.coordinates + 3 * first_vertex, x, y, z);
    float* const out = work.normals + 3 * first_vertex;
    if (first_vertex + frame_lanes <= work.vertex_count) {
        if (work.stream)
            Isa::template store_points<true>(x, y, z, out);
        else
            Isa::template store_points<false>(x, y, z, out);
        return;
    }
    for (std::size_t l = 0; l < work.vertex_count - first_vertex; ++l) {
        out[3 * l + 0] = x[l];
        out[3 * l + 1] = y[l];
        out[3 * l + 2] = z[l];
    }
}

/// Chunk `chunk`: its positions and, interleaved, the normals of its blocks that read only its
/// own vertices. In batches of deform_batch_blocks: the positions every block of the batch reads
/// (the binding stores each block's reach), then the batch's normals, while those positions are
/// in the cache. (Block by block, the frame arithmetic of each normal block stalls the streaming
/// of the weights; whole chunks one after the other leave the positions to fall out of L2.)
template <class Isa, bool with_normals, class Run>
inline void deform_chunk(const FrameWork<Run>& work, std::size_t chunk) {
    constexpr std::size_t lanes = frame_lanes;
    const std::size_t block_count = (work.vertex_count + lanes - 1) / lanes;
    const std::size_t first_block = chunk * deform_chunk_blocks;
    const std::size_t end_block = std::min(block_count, first_block + deform_chunk_blocks);
    const std::size_t first = first_block * lanes;
    const std::size_t last = std::min(work.vertex_count, end_block * lanes);
    // The positions of vertices [next, last), whole weight blocks in vertex order, computed on
    // demand. Runs start anywhere, so a weight block is not a normal block.
    std::size_t run = static_cast<std::size_t>(
        std::upper_bound(work.runs, work.runs + work.run_count, first,
                         [](std::size_t v, const Run& r) { return v < r.first_vertex; }) -
        work.runs);
    run = run == 0 ? 0 : run - 1;
    std::size_t next = first;
    const auto advance_to = [&](std::size_t to) {
        to = std::min(to, last);
        while (next < to) {
            while (work.runs[run].first_vertex + work.runs[run].vertex_count <= next)
                ++run;
            const Run& r = work.runs[run];
            const std::uint32_t* chain = nullptr;
            std::size_t width = 0;
            if (r.chain != work.no_chain) {
                chain = work.chain_controls + work.chain_offsets[r.chain];
                width = work.chain_offsets[r.chain + 1] - work.chain_offsets[r.chain];
            }
            const std::size_t block = (next - r.first_vertex) / lanes;
            const std::size_t block_first = r.first_vertex + block * lanes;
            const std::size_t end =
                std::min({block_first + lanes, r.first_vertex + std::size_t{r.vertex_count}, last});
            Lanes8 x, y, z;
            blend_block(work.weights + r.weight_offset + block * (width + 3) * lanes, chain, width,
                        work.controls, x, y, z);
            if (next == block_first && end == block_first + lanes) {
                Isa::template store_points<false>(x, y, z, work.positions + 3 * block_first);
            } else {
                for (std::size_t v = next; v < end; ++v) {
                    const std::size_t l = v - block_first;
                    work.positions[3 * v + 0] = x[l];
                    work.positions[3 * v + 1] = y[l];
                    work.positions[3 * v + 2] = z[l];
                }
            }
            next = end;
        }
    };
    if (with_normals && !work.late)
        for (std::size_t batch = first_block; batch < end_block; batch += deform_batch_blocks) {
            const std::size_t batch_end = std::min(end_block, batch + deform_batch_blocks);
            std::size_t reach = 0;
            for (std::size_t block = batch; block < batch_end; ++block)
                if (work.reach[block] != foreign_reach)
                    reach = std::max(reach, block * lanes + work.reach[block] + 1);
            advance_to(reach);
            for (std::size_t block = batch; block < batch_end; ++block)
                if (work.reach[block] != foreign_reach) normal_block<Isa>(work, block);
        }
    advance_to(last);
}

/// After every position is in place: the normals of the blocks of [first_block, end_block)
/// that read another chunk's vertices (or all of them, work.late).
template <class Isa, class Run>
inline void late_normals(const FrameWork<Run>& work, std::size_t first_block,
                         std::size_t end_block) {
    for (std::size_t block = first_block; block < end_block; ++block)
        if (work.late || work.reach[block] == foreign_reach) normal_block<Isa>(work, block);
}

template <class Run, bool with_normals>
void portable_chunk(const FrameWork<Run>& work, std::size_t chunk) {
    deform_chunk<PortableIsa, with_normals>(work, chunk);
}
template <class Run>
void portable_late(const FrameWork<Run>& work, std::size_t first_block, std::size_t end_block) {
    late_normals<PortableIsa>(work, first_block, end_block);
}
#if TREECAGE_X86
template <class Run, bool with_normals>
__attribute__((target("avx2"), flatten)) void avx2_chunk(const FrameWork<Run>& work,
                                                         std::size_t chunk) {
    deform_chunk<Avx2Isa, with_normals>(work, chunk);
}
template <class Run>
__attribute__((target("avx2"), flatten)) void avx2_late(const FrameWork<Run>& work,
                                                        std::size_t first_block,
                                                        std::size_t end_block) {
    late_normals<Avx2Isa>(work, first_block, end_block);
}
#endif

}  // namespace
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

Status DeformJob::Run() const {
    if (Status s = Validate(); !s) return s;
    const Binding& b = *binding;
    const std::size_t vertex_count = b.vertex_count_;
    float* const out_normals = normals.empty() ? nullptr : normals.data();
    // Automatic: a small mesh deforms faster on one thread than a team takes to wake.
    const int thread_count = threads > 0            ? threads
                             : vertex_count < 32768 ? 1
                                                    : omp_get_max_threads();
    const std::size_t block_count = (vertex_count + lanes - 1) / lanes;
    constexpr std::size_t chunk_blocks = detail::deform_chunk_blocks;
    const std::size_t chunk_count = (block_count + chunk_blocks - 1) / chunk_blocks;
    const detail::FrameWork<Binding::Run> work{
        .runs = b.runs_.data(),
        .run_count = b.runs_.size(),
        .no_chain = Binding::no_chain,
        .weights = b.weights_.data(),
        .chain_offsets = b.chain_offsets_.data(),
        .chain_controls = b.chain_controls_.data(),
        .controls = controls.data(),
        .positions = positions.data(),
        .vertex_count = vertex_count,
        .normals = out_normals,
        .block_offsets = b.normal_block_offsets_.data(),
        .block_slots = b.normal_block_slots_.data(),
        .fans = b.fan_entries_.data(),
        .coordinates = b.normal_coordinates_.data(),
        .reach = b.normal_block_reach_.data(),
        // The normals are never read back here: write them past the caches (no read for
        // ownership, 12 B per vertex less traffic) when the output is 16-byte aligned.
        .stream = reinterpret_cast<std::uintptr_t>(out_normals) % 16 == 0,
        .late = path == DeformPath::reference,
    };
    using Chunk = void (*)(const detail::FrameWork<Binding::Run>&, std::size_t);
    using Late = void (*)(const detail::FrameWork<Binding::Run>&, std::size_t, std::size_t);
    Chunk chunk_kernel = out_normals != nullptr ? detail::portable_chunk<Binding::Run, true>
                                                : detail::portable_chunk<Binding::Run, false>;
    Late late_kernel = detail::portable_late<Binding::Run>;
#if TREECAGE_X86
    if (path == DeformPath::best && detail::has_avx2()) {
        chunk_kernel = out_normals != nullptr ? detail::avx2_chunk<Binding::Run, true>
                                              : detail::avx2_chunk<Binding::Run, false>;
        late_kernel = detail::avx2_late<Binding::Run>;
    }
#endif
    // Chunks of whole blocks go to whichever thread is free (a core taken by other work does not
    // hold the frame up). A block that reads another chunk's positions waits for the barrier.
    // Every vertex's arithmetic is the same whoever computes it and when, so the bits do not
    // depend on the threads.
    std::atomic<std::size_t> next_chunk{0}, next_late_chunk{0};

#pragma omp parallel num_threads(thread_count)
    {
        for (;;) {
            const std::size_t chunk = next_chunk.fetch_add(1, std::memory_order_relaxed);
            if (chunk >= chunk_count) break;
            chunk_kernel(work, chunk);
        }
        if (out_normals != nullptr) {
            // The blocks that read another chunk's positions, once every position is in place.
#pragma omp barrier
            for (;;) {
                const std::size_t chunk = next_late_chunk.fetch_add(1, std::memory_order_relaxed);
                if (chunk >= chunk_count) break;
                const std::size_t first_block = chunk * chunk_blocks;
                late_kernel(work, first_block, std::min(block_count, first_block + chunk_blocks));
            }
            // Streaming stores are weakly ordered: finish them before the team disbands.
            if (work.stream) detail::store_fence();
        }
    }
    return ok_status();
}

}  // namespace treecage
