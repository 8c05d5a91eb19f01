#include "treecage/deform/deform_job.hpp"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>

#include "detail/normal_groups.hpp"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define TREECAGE_X86 1
#endif

namespace treecage {
namespace detail {
namespace {

constexpr int vector_lanes = int(block_lanes);

// The arithmetic is written on float vectors (GCC/Clang vector extensions) of each build's own
// width, Isa::Lanes: 8 lanes (one AVX register, a whole weight block) in the AVX builds, 4 (one
// SSE or NEON register, half a block) in the portable one, where an 8-lane vector would be kept in
// memory between operations. Element-wise IEEE operations, no FMA (-ffp-contract=off), so every
// path gives every lane the same bits.
using Lanes8 = float __attribute__((vector_size(32)));
using Mask8 = std::int32_t __attribute__((vector_size(32)));
using Lanes4 = float __attribute__((vector_size(16)));
using Mask4 = std::int32_t __attribute__((vector_size(16)));

template <class V>
inline constexpr std::size_t lanes_of = sizeof(V) / sizeof(float);

// Vectors by reference only: returning one by value would change the ABI between the AVX and
// the baseline code.
template <class V>
inline void load(const float* p, V& v) {
    std::memcpy(&v, p, sizeof v);
}

template <class V>
inline void splat(float x, V& v) {
    for (std::size_t l = 0; l < lanes_of<V>; ++l)
        v[l] = x;
}

void store_fence() {
#if defined(__SSE2__)
    _mm_sfence();
#endif
}

// ---- The instruction sets. They differ in how data moves (the interleaving stores) and in how
// the instructions are encoded, nothing else: the arithmetic (blend_block, group_cofactors,
// normal_block below) is one source compiled for each, element-wise IEEE operations without FMA,
// so all give every lane the same bits.

/// The baseline build (SSE2 on x86-64, plain vector code elsewhere): half a block at a time.
struct PortableIsa {
    using Lanes = Lanes4;
    using Mask = Mask4;
    /// Controls from a SplatControls table (a broadcast costs instructions here).
    static constexpr bool splat_controls = true;
    /// 1/√x lane by lane, correctly rounded.
    static void inverse_sqrt(const Lanes4& x, Lanes4& result) {
#if defined(__SSE2__)
        __m128 v;
        std::memcpy(&v, &x, sizeof v);
        v = _mm_div_ps(_mm_set1_ps(1.0f), _mm_sqrt_ps(v));
        std::memcpy(&result, &v, sizeof v);
#else
        for (std::size_t l = 0; l < 4; ++l)
            result[l] = 1.0f / std::sqrt(x[l]);
#endif
    }
    /// out[3l..3l+2] = (x[l], y[l], z[l]) for the 4 lanes; streaming needs out 16-byte aligned.
    template <bool streaming>
    static void store_points(const Lanes4& xv, const Lanes4& yv, const Lanes4& zv, float* out) {
#if defined(__SSE2__)
        const auto store = [](float* to, __m128 v) {
            if constexpr (streaming)
                _mm_stream_ps(to, v);
            else
                _mm_storeu_ps(to, v);
        };
        __m128 vx, vy, vz;
        std::memcpy(&vx, &xv, sizeof vx);
        std::memcpy(&vy, &yv, sizeof vy);
        std::memcpy(&vz, &zv, sizeof vz);
        const __m128 lo = _mm_unpacklo_ps(vx, vy);                           // x0 y0 x1 y1
        const __m128 hi = _mm_unpackhi_ps(vx, vy);                           // x2 y2 x3 y3
        const __m128 zx = _mm_shuffle_ps(vz, lo, _MM_SHUFFLE(2, 2, 0, 0));   // z0 z0 x1 x1
        const __m128 yz = _mm_shuffle_ps(lo, vz, _MM_SHUFFLE(1, 1, 3, 3));   // y1 y1 z1 z1
        const __m128 zx3 = _mm_shuffle_ps(vz, hi, _MM_SHUFFLE(2, 2, 2, 2));  // z2 z2 x3 x3
        const __m128 yz3 = _mm_shuffle_ps(hi, vz, _MM_SHUFFLE(3, 3, 3, 3));  // y3 y3 z3 z3
        store(out, _mm_shuffle_ps(lo, zx, _MM_SHUFFLE(2, 0, 1, 0)));         // x0 y0 z0 x1
        store(out + 4, _mm_shuffle_ps(yz, hi, _MM_SHUFFLE(1, 0, 2, 0)));     // y1 z1 x2 y2
        store(out + 8, _mm_shuffle_ps(zx3, yz3, _MM_SHUFFLE(2, 0, 2, 0)));   // z2 x3 y3 z3
#else
        for (std::size_t l = 0; l < 4; ++l) {
            out[3 * l + 0] = xv[l];
            out[3 * l + 1] = yv[l];
            out[3 * l + 2] = zv[l];
        }
#endif
    }
};

#if TREECAGE_X86
/// AVX2 (no FMA: -ffp-contract=off holds here too), with the data moved by hand.
struct Avx2Isa {
    using Lanes = Lanes8;
    using Mask = Mask8;
    static constexpr bool splat_controls = true;
    __attribute__((target("avx2"))) static void inverse_sqrt(const Lanes8& x, Lanes8& result) {
        __m256 v;
        std::memcpy(&v, &x, sizeof v);
        v = _mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_sqrt_ps(v));
        std::memcpy(&result, &v, sizeof v);
    }

    // Eight x, y, z lanes interleaved in registers: nine permutes, six blends, three stores (two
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

/// AVX-512 (F and VL): the AVX2 path's 8-lane code encoded with EVEX, and its own interleaving
/// stores. Each control's broadcast goes into its multiply as a memory operand ({1to8}) instead of
/// an instruction of its own, and the compiler has 32 vector registers. The same operations lane by
/// lane (no FMA), so the same bits.
struct Avx512Isa {
    using Lanes = Lanes8;
    using Mask = Mask8;
    /// Controls looked up: the multiplies broadcast them from memory ({1to8}) for nothing, where a
    /// SplatControls table measured 4–10 % slower on two threads.
    static constexpr bool splat_controls = false;
    __attribute__((target("avx512f,avx512vl,avx2"))) static void inverse_sqrt(const Lanes8& x,
                                                                              Lanes8& result) {
        Avx2Isa::inverse_sqrt(x, result);
    }

    /// Output register r of the interleaving takes float 8r + i from x, y or z of lane
    /// (8r + i) / 3: xy[r][i] indexes x (0–7) or y (8–15), z[r][i] is the lane of z, and bit i of
    /// z_mask[r] says that float comes from z.
    struct Interleave {
        alignas(32) std::int32_t xy[3][8];
        alignas(32) std::int32_t z[3][8];
        std::uint8_t z_mask[3];
    };
    static constexpr Interleave interleave() {
        Interleave t{};
        for (int r = 0; r < 3; ++r)
            for (int i = 0; i < 8; ++i) {
                const int at = 8 * r + i, lane = at / 3, component = at % 3;
                t.xy[r][i] = component == 1 ? 8 + lane : lane;
                t.z[r][i] = lane;
                if (component == 2) t.z_mask[r] = std::uint8_t(t.z_mask[r] | (1u << i));
            }
        return t;
    }

    // Eight x, y, z lanes interleaved in registers: a two-source permute and a masked permute a
    // register (six, where AVX2 takes nine permutes and six blends), then stored as Avx2Isa does.
    template <bool streaming>
    __attribute__((target("avx512f,avx512vl,avx2"))) static void store_points(const Lanes8& xv,
                                                                              const Lanes8& yv,
                                                                              const Lanes8& zv,
                                                                              float* out) {
        static constexpr Interleave table = interleave();
        __m256 x, y, z;
        std::memcpy(&x, &xv, sizeof x);
        std::memcpy(&y, &yv, sizeof y);
        std::memcpy(&z, &zv, sizeof z);
        __m256 o[3];
        for (int r = 0; r < 3; ++r)
            o[r] = _mm256_mask_permutexvar_ps(
                _mm256_permutex2var_ps(
                    x, _mm256_load_si256(reinterpret_cast<const __m256i*>(table.xy[r])), y),
                __mmask8(table.z_mask[r]),
                _mm256_load_si256(reinterpret_cast<const __m256i*>(table.z[r])), z);
        if constexpr (!streaming) {
            for (int r = 0; r < 3; ++r)
                _mm256_storeu_ps(out + 8 * r, o[r]);
        } else if (reinterpret_cast<std::uintptr_t>(out) % 32 == 0) {
            for (int r = 0; r < 3; ++r)
                _mm256_stream_ps(out + 8 * r, o[r]);
        } else {
            for (int r = 0; r < 3; ++r) {
                _mm_stream_ps(out + 8 * r, _mm256_castps256_ps128(o[r]));
                _mm_stream_ps(out + 8 * r + 4, _mm256_extractf128_ps(o[r], 1));
            }
        }
    }
};
#endif

bool has_avx2() {
#if TREECAGE_X86
    static const bool avx2 = __builtin_cpu_supports("avx2");
    return avx2;
#else
    return false;
#endif
}

bool has_avx512() {
#if TREECAGE_X86
    static const bool avx512 =
        has_avx2() && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl");
    return avx512;
#else
    return false;
#endif
}

/// Lanes [from, to) of x, y, z (Isa::Lanes) interleaved to out (lane 0's point), all of them
/// streamed when `stream` (out 16-byte aligned). Cut by its run or chunk, they are interleaved
/// whole into a buffer and their part copied (indexing the vectors lane by lane would keep them in
/// memory on every path).
template <class Isa, class V>
inline void store_part(const V& x, const V& y, const V& z, bool stream, float* out,
                       std::size_t from, std::size_t to) {
    if (from == 0 && to == lanes_of<V>) {
        if (stream)
            Isa::template store_points<true>(x, y, z, out);
        else
            Isa::template store_points<false>(x, y, z, out);
        return;
    }
    float points[3 * lanes_of<V>];
    Isa::template store_points<false>(x, y, z, points);
    std::memcpy(out + 3 * from, points + 3 * from, 3 * (to - from) * sizeof(float));
}

/// A run's chain of controls as the kernels read it: d(k, c) is component c of its k-th control.
/// ChainControls looks each control up (an index load and an address computation a control, and
/// a broadcast per component); SplatControls holds every component broadcast to a vector, filled
/// once per run, so that a multiply takes it as a plain memory operand (AVX2: 5–9 % less time a
/// frame with normals). The same floats either way, so the same bits.
struct ChainControls {
    const std::uint32_t* chain;
    const float* controls;
    float operator()(std::size_t k, int c) const {
        return controls[3 * std::size_t{chain[k]} + std::size_t(c)];
    }
};

/// Chains of up to this many controls (every rig up to D = 4, S = 7) use a SplatControls table:
/// 12 KB on the stack (6 KB in the portable build).
inline constexpr std::size_t splat_controls_max = 128;

template <class V>
struct SplatControls {
    V d[splat_controls_max][3];
    const V& operator()(std::size_t k, int c) const { return d[k][c]; }
    void fill(const ChainControls& chain, std::size_t width) {
        for (std::size_t k = 0; k < width; ++k)
            for (int c = 0; c < 3; ++c)
                splat(chain(k, c), d[k][c]);
    }
};

/// A weight block's vertices, Isa::Lanes of them from w: x = rest + Σ_k w_k d_k, the chain's
/// controls broadcast and the weights one vector per row, summed in row order (the same bits on
/// every path). w: the first of the block's (width + 3) rows of vector_lanes floats, at the part's
/// lane; d: the chain's width controls. Like every kernel here, a template on the instruction set,
/// so that each build gets its own copy (never a baseline one called from the AVX code).
template <class Isa, class Controls, class V = typename Isa::Lanes>
inline void blend_block(const float* w, const Controls& d, std::size_t width, V& x, V& y, V& z) {
    V ax{}, ay{}, az{}, wk;
    for (std::size_t k = 0; k < width; ++k) {
        load(w + k * vector_lanes, wk);
        ax += wk * d(k, 0);
        ay += wk * d(k, 1);
        az += wk * d(k, 2);
    }
    V rx, ry, rz;
    load(w + width * vector_lanes, rx);
    load(w + (width + 1) * vector_lanes, ry);
    load(w + (width + 2) * vector_lanes, rz);
    x = ax + rx;
    y = ay + ry;
    z = az + rz;
}

/// The normal map of each block of a group: M = cof(J), J = I + G, G = Σ_k d_k ∇w_kᵀ, for the
/// group_blocks blocks at once (a lane per block). m[3j + i]: row i of column j of M, i.e.
/// column j = (J e_{j+1}) × (J e_{j+2}); still[b]: G of block b is zero (M = I, the rest normals
/// stand as they are).
struct GroupCofactors {
    float m[9][group_blocks];
    std::int32_t still[group_blocks];
};

/// Lanes [p, p + Isa::Lanes) of a group's normal maps; gradient: the group's rows at lane p.
template <class Isa, class Controls>
inline void group_cofactors_part(const float* gradient, const Controls& d, std::size_t width,
                                 GroupCofactors& out, std::size_t p) {
    using V = typename Isa::Lanes;
    using M = typename Isa::Mask;
    V g00{}, g01{}, g02{}, g10{}, g11{}, g12{}, g20{}, g21{}, g22{};
    for (std::size_t k = 0; k < width; ++k) {
        V gx, gy, gz;
        load(gradient + (3 * k + 0) * group_blocks, gx);
        load(gradient + (3 * k + 1) * group_blocks, gy);
        load(gradient + (3 * k + 2) * group_blocks, gz);
        g00 += gx * d(k, 0);
        g01 += gy * d(k, 0);
        g02 += gz * d(k, 0);
        g10 += gx * d(k, 1);
        g11 += gy * d(k, 1);
        g12 += gz * d(k, 1);
        g20 += gx * d(k, 2);
        g21 += gy * d(k, 2);
        g22 += gz * d(k, 2);
    }
    // The columns of J.
    const V ax = g00 + 1.0f, ay = g10, az = g20;
    const V bx = g01, by = g11 + 1.0f, bz = g21;
    const V cx = g02, cy = g12, cz = g22 + 1.0f;
    const V m[9] = {by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx,   // b × c
                    cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax,   // c × a
                    ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx};  // a × b
    for (int e = 0; e < 9; ++e)
        std::memcpy(out.m[e] + p, &m[e], sizeof m[e]);
    const M still = (g00 == 0.0f) & (g01 == 0.0f) & (g02 == 0.0f) & (g10 == 0.0f) & (g11 == 0.0f) &
                    (g12 == 0.0f) & (g20 == 0.0f) & (g21 == 0.0f) & (g22 == 0.0f);
    std::memcpy(out.still + p, &still, sizeof still);
}

/// gradient: 3·width rows of group_blocks floats (see normal_groups.hpp); d: the chain's width
/// controls. Summed in row order, so the same bits on every path.
template <class Isa, class Controls>
inline void group_cofactors(const float* gradient, const Controls& d, std::size_t width,
                            GroupCofactors& out) {
    using V = typename Isa::Lanes;
    constexpr std::size_t part = lanes_of<V>;
    static_assert(group_blocks % part == 0);
    for (std::size_t p = 0; p < group_blocks; p += part)
        group_cofactors_part<Isa>(gradient + p, d, width, out, p);
}

/// x, y, z ← normalize(M·n) for the rest normals n = (x, y, z), or n itself where M·n vanishes
/// or overflows, or where `moving` is false. M: its 9 entries as in GroupCofactors::m, each one
/// vector (a map per lane) or one float (a block's map, which the multiplies take as a broadcast
/// operand): the same operations in the same order either way.
template <class Isa, class Entry, class V = typename Isa::Lanes, class M = typename Isa::Mask>
inline void turn_normals(const Entry (&m)[9], const M& moving, V& x, V& y, V& z) {
    const V nx = x, ny = y, nz = z;
    const V mx = m[0] * nx + m[3] * ny + m[6] * nz;
    const V my = m[1] * nx + m[4] * ny + m[7] * nz;
    const V mz = m[2] * nx + m[5] * ny + m[8] * nz;
    const V squared = mx * mx + my * my + mz * mz;
    V scale;
    Isa::inverse_sqrt(squared, scale);
    const M usable = moving & (squared > 0.0f) & (squared <= FLT_MAX);
    x = usable ? mx * scale : nx;
    y = usable ? my * scale : ny;
    z = usable ? mz * scale : nz;
}

/// The normals of a block's vertices p … p + Isa::Lanes: normalize(M·n) for their rest normals
/// (rest: the first of the block's 3 rows x, y, z of vector_lanes floats, at lane p), the rest
/// normal itself where M = I (bit for bit) or where M·n vanishes or overflows. M is lane `lane` of
/// the group's maps for every vertex of a coarse block, or, for a fine block, each vertex's own
/// (lanes = vertices). Writes the part's lanes [from, to) to out (its first vertex's normal),
/// streaming them all when `stream` (out 16-byte aligned).
template <class Isa>
inline void normal_part(const GroupCofactors& c, std::size_t lane, bool fine, const float* rest,
                        std::size_t p, bool stream, float* out, std::size_t from, std::size_t to) {
    using V = typename Isa::Lanes;
    using M = typename Isa::Mask;
    V x, y, z;
    load(rest, x);
    load(rest + vector_lanes, y);
    load(rest + 2 * vector_lanes, z);
    if (fine) {
        V m[9];
        for (int e = 0; e < 9; ++e)
            load(c.m[e] + p, m[e]);
        M moving;
        std::memcpy(&moving, c.still + p, sizeof moving);
        turn_normals<Isa>(m, ~moving, x, y, z);
    } else if (!c.still[lane]) {
        float m[9];
        for (int e = 0; e < 9; ++e)
            m[e] = c.m[e][lane];
        turn_normals<Isa>(m, M{} - 1, x, y, z);
    }
    store_part<Isa>(x, y, z, stream, out, from, to);
}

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
    float* normals;                      // #V×3 out, or null for none
    const float* groups;                 // the normal groups (normal_groups.hpp)
    const std::uint32_t* block_entries;  // per block, by Run::first_block
    bool stream_normals;                 // normals 16-byte aligned: streaming stores
    bool stream_positions;               // positions 16-byte aligned: streaming stores
};

/// Vertices [lo, hi) of run r, block by block (see chunk_pass); d: the run's width controls.
template <class Isa, bool positions, bool normals, class Run, class Controls>
inline void run_blocks(const FrameWork<Run>& work, const Run& r, const Controls& d,
                       std::size_t width, std::size_t lo, std::size_t hi) {
    using V = typename Isa::Lanes;
    constexpr std::size_t lanes = block_lanes, part = lanes_of<V>;
    static_assert(lanes % part == 0);
    const std::size_t base = r.first_vertex - r.first_vertex % lanes;
    const std::size_t end_block = (hi - base + lanes - 1) / lanes;
    const float* group = nullptr;
    GroupCofactors cofactors;
    for (std::size_t block = (lo - base) / lanes; block < end_block; ++block) {
        const std::size_t v0 = base + block * lanes;
        const std::size_t from = std::max(v0, lo) - v0;
        const std::size_t to = std::min(v0 + lanes, hi) - v0;
        std::uint32_t entry = 0;
        if constexpr (normals) {
            // A new group: its normal maps, for all its blocks at once.
            entry = work.block_entries[r.first_block + block];
            const float* const at =
                work.groups + std::size_t{entry >> entry_offset_shift} * group_offset_unit;
            if (at != group) {
                group = at;
                group_cofactors<Isa>(group, d, width, cofactors);
            }
        }
        // The block a part (Isa::Lanes of its vertices) at a time: one in the AVX builds.
        for (std::size_t p = 0; p < lanes; p += part) {
            if (to <= p || from >= p + part) continue;  // none of the part's lanes in [from, to)
            const std::size_t part_from = std::max(from, p) - p;
            const std::size_t part_to = std::min(to, p + part) - p;
            if constexpr (positions) {
                V x, y, z;
                blend_block<Isa>(work.weights + r.weight_offset + block * (width + 3) * lanes + p,
                                 d, width, x, y, z);
                store_part<Isa>(x, y, z, work.stream_positions, work.positions + 3 * (v0 + p),
                                part_from, part_to);
            }
            if constexpr (normals) {
                const std::size_t lane = entry & entry_lane_mask;
                normal_part<Isa>(cofactors, lane, (entry & fine_block_bit) != 0,
                                 group + 3 * width * group_blocks + 3 * lanes * lane + p, p,
                                 work.stream_normals, work.normals + 3 * (v0 + p), part_from,
                                 part_to);
            }
        }
    }
}

/// Chunk `chunk` (vertices [chunk·deform_chunk_vertices, …)): with `positions`, its positions;
/// with `normals`, its normals, group by group (a group's normal maps, then each block's
/// positions and normals). A run's blocks are aligned to the vertex index (block b of a run
/// starting at vertex f holds vertices f − f mod 8 + 8b …, only those of the run), so every block
/// lies in one chunk and a whole block's outputs are aligned like the arrays.
template <class Isa, bool positions, bool normals, class Run>
inline void chunk_pass(const FrameWork<Run>& work, std::size_t chunk) {
    const std::size_t first = chunk * deform_chunk_vertices;
    const std::size_t last = std::min(work.vertex_count, first + deform_chunk_vertices);
    std::size_t run = static_cast<std::size_t>(
        std::upper_bound(work.runs, work.runs + work.run_count, first,
                         [](std::size_t v, const Run& r) { return v < r.first_vertex; }) -
        work.runs);
    SplatControls<typename Isa::Lanes> splat;
    for (run = run == 0 ? 0 : run - 1; run < work.run_count && work.runs[run].first_vertex < last;
         ++run) {
        const Run& r = work.runs[run];
        const std::uint32_t* chain = nullptr;
        std::size_t width = 0;
        if (r.chain != work.no_chain) {
            chain = work.chain_controls + work.chain_offsets[r.chain];
            width = work.chain_offsets[r.chain + 1] - work.chain_offsets[r.chain];
        }
        const std::size_t lo = std::max<std::size_t>(first, r.first_vertex);
        const std::size_t hi = std::min<std::size_t>(last, r.first_vertex + r.vertex_count);
        if (lo >= hi) continue;
        const ChainControls indexed{chain, work.controls};
        if (Isa::splat_controls && width <= splat_controls_max) {
            splat.fill(indexed, width);
            run_blocks<Isa, positions, normals>(work, r, splat, width, lo, hi);
        } else {
            run_blocks<Isa, positions, normals>(work, r, indexed, width, lo, hi);
        }
    }
}

/// What a chunk does: positions and normals together (normals: 0 none, 1 with the positions,
/// 2 in a pass of their own after the chunk's positions, DeformPath::reference).
template <class Isa, int normals, class Run>
inline void deform_chunk(const FrameWork<Run>& work, std::size_t chunk) {
    if constexpr (normals == 1) {
        chunk_pass<Isa, true, true>(work, chunk);
    } else {
        chunk_pass<Isa, true, false>(work, chunk);
        if constexpr (normals == 2) chunk_pass<Isa, false, true>(work, chunk);
    }
}

template <class Run, int normals>
void portable_chunk(const FrameWork<Run>& work, std::size_t chunk) {
    deform_chunk<PortableIsa, normals>(work, chunk);
}
#if TREECAGE_X86
template <class Run, int normals>
__attribute__((target("avx2"), flatten)) void avx2_chunk(const FrameWork<Run>& work,
                                                         std::size_t chunk) {
    deform_chunk<Avx2Isa, normals>(work, chunk);
}
template <class Run, int normals>
__attribute__((target("avx512f,avx512vl,avx2"), flatten)) void avx512_chunk(
    const FrameWork<Run>& work, std::size_t chunk) {
    deform_chunk<Avx512Isa, normals>(work, chunk);
}
#endif

}  // namespace
}  // namespace detail

namespace {

constexpr std::size_t lanes = Binding::lanes;
static_assert(lanes == detail::block_lanes);
static_assert(detail::deform_chunk_vertices % lanes == 0);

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
    constexpr std::size_t chunk_vertices = detail::deform_chunk_vertices;
    // A frame that moves more than a last-level cache leaves nothing of its outputs in it.
    constexpr std::size_t streaming_traffic = std::size_t{32} << 20;
    const bool streaming = stores == OutputStores::streaming ||
                           (stores == OutputStores::automatic &&
                            b.frame_traffic_bytes(out_normals != nullptr) >= streaming_traffic);
    const std::size_t chunk_count = (vertex_count + chunk_vertices - 1) / chunk_vertices;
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
        .groups = b.normal_groups_.data(),
        .block_entries = b.normal_blocks_.data(),
        // Neither output is read back here (normals read no positions): write whole blocks past
        // the caches (no read for ownership, 12 B per vertex and output less traffic) when the
        // array is 16-byte aligned and streaming is asked for or pays.
        .stream_normals = streaming && reinterpret_cast<std::uintptr_t>(out_normals) % 16 == 0,
        .stream_positions =
            streaming && reinterpret_cast<std::uintptr_t>(positions.data()) % 16 == 0,
    };
    using Chunk = void (*)(const detail::FrameWork<Binding::Run>&, std::size_t);
    const int normal_mode = out_normals == nullptr ? 0 : path == DeformPath::reference ? 2 : 1;
    Chunk chunk_kernel = normal_mode == 0   ? detail::portable_chunk<Binding::Run, 0>
                         : normal_mode == 1 ? detail::portable_chunk<Binding::Run, 1>
                                            : detail::portable_chunk<Binding::Run, 2>;
#if TREECAGE_X86
    if (path == DeformPath::best && detail::has_avx512())
        chunk_kernel = normal_mode == 0 ? detail::avx512_chunk<Binding::Run, 0>
                                        : detail::avx512_chunk<Binding::Run, 1>;
    else if ((path == DeformPath::best || path == DeformPath::avx2) && detail::has_avx2())
        chunk_kernel = normal_mode == 0 ? detail::avx2_chunk<Binding::Run, 0>
                                        : detail::avx2_chunk<Binding::Run, 1>;
#endif
    // Chunks go to whichever thread is free (a core taken by other work does not hold the frame
    // up). Every vertex's arithmetic is the same whoever computes it and when, so the bits do not
    // depend on the threads; normals read no positions, so no chunk waits for another.
    std::atomic<std::size_t> next_chunk{0};
#pragma omp parallel num_threads(thread_count)
    {
        for (;;) {
            const std::size_t chunk = next_chunk.fetch_add(1, std::memory_order_relaxed);
            if (chunk >= chunk_count) break;
            chunk_kernel(work, chunk);
        }
        // Streaming stores are weakly ordered: finish them before the team disbands.
        if (streaming) detail::store_fence();
    }
    return ok_status();
}

}  // namespace treecage
