#include "treecage/deform/deform_job.hpp"

#include <omp.h>

#include <algorithm>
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

// out[3l..3l+2] = (x[l], y[l], z[l]) for the 8 lanes, with streaming stores. out must be
// 16-byte aligned.
void stream_interleaved(const float* x, const float* y, const float* z, float* out) {
#if defined(__SSE2__)
    for (int h = 0; h < frame_lanes; h += 4) {
        const __m128 vx = _mm_loadu_ps(x + h), vy = _mm_loadu_ps(y + h), vz = _mm_loadu_ps(z + h);
        const __m128 lo = _mm_unpacklo_ps(vx, vy);                                    // x0 y0 x1 y1
        const __m128 hi = _mm_unpackhi_ps(vx, vy);                                    // x2 y2 x3 y3
        const __m128 zx = _mm_shuffle_ps(vz, lo, _MM_SHUFFLE(2, 2, 0, 0));            // z0 z0 x1 x1
        const __m128 yz = _mm_shuffle_ps(lo, vz, _MM_SHUFFLE(1, 1, 3, 3));            // y1 y1 z1 z1
        const __m128 zx3 = _mm_shuffle_ps(vz, hi, _MM_SHUFFLE(2, 2, 2, 2));           // z2 z2 x3 x3
        const __m128 yz3 = _mm_shuffle_ps(hi, vz, _MM_SHUFFLE(3, 3, 3, 3));           // y3 y3 z3 z3
        _mm_stream_ps(out + 3 * h, _mm_shuffle_ps(lo, zx, _MM_SHUFFLE(2, 0, 1, 0)));  // x0 y0 z0 x1
        _mm_stream_ps(out + 3 * h + 4,
                      _mm_shuffle_ps(yz, hi, _MM_SHUFFLE(1, 0, 2, 0)));  // y1 z1 x2 y2
        _mm_stream_ps(out + 3 * h + 8,
                      _mm_shuffle_ps(zx3, yz3, _MM_SHUFFLE(2, 0, 2, 0)));  // z2 x3 y3 z3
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
    slots &= ~uniform_block_bit;
    const auto own = [&](Row& row) {
        own_positions(positions, first_vertex, vertex_count - 1, row);
    };
    if (uniform)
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
    const bool uniform = slots & uniform_block_bit;
    slots &= ~uniform_block_bit;
    if (uniform)
        block_frames(
            slots, frames, own,
            [&](std::uint32_t j, Row & row) __attribute__((target("avx2"))) {
                // Lane l's neighbour: vertex first_vertex + l + offset (see uniform_entry).
                const std::ptrdiff_t offset = std::int32_t(entries[j]) >> 1;
                avx2_load_points(positions + 3 * (std::ptrdiff_t(first_vertex) + offset), row);
                row.open = Lanes8{} + (entries[j] & 1u ? 0.0f : 1.0f);
            },
            inverse_sqrt);
    else
        block_frames(
            slots, frames, own,
            [&](std::uint32_t j, Row & row) __attribute__((target("avx2"))) {
                avx2_gather_row(positions, entries + std::size_t(j) * frame_lanes, row);
            },
            inverse_sqrt);
}
#endif

}  // namespace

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

constexpr int lanes = Binding::lanes;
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
    const float* const control_data = controls.data();
    float* const out_positions = positions.data();
    float* const out_normals = normals.empty() ? nullptr : normals.data();
    const Binding::Run* const runs = b.runs_.data();
    const std::size_t run_count = b.runs_.size();
    const float* const weights = b.weights_.data();
    const std::uint32_t* const chain_offsets = b.chain_offsets_.data();
    const std::uint32_t* const chain_controls = b.chain_controls_.data();
    // Automatic: a small mesh deforms faster on one thread than a team takes to wake.
    const int thread_count = threads > 0            ? threads
                             : vertex_count < 32768 ? 1
                                                    : omp_get_max_threads();

#pragma omp parallel num_threads(thread_count)
    {
        const auto team = static_cast<std::size_t>(omp_get_num_threads());
        const auto me = static_cast<std::size_t>(omp_get_thread_num());
        const std::size_t begin = vertex_count * me / team;
        const std::size_t end = vertex_count * (me + 1) / team;

        // Positions: per run, per block of `lanes` vertices, x = rest + Σ_k w_k d_k with the
        // chain's controls broadcast and the block's weights one vector per row.
        std::size_t r =
            static_cast<std::size_t>(std::upper_bound(runs, runs + run_count, begin,
                                                      [](std::size_t v, const Binding::Run& run) {
                                                          return v < run.first_vertex;
                                                      }) -
                                     runs);
        r = r == 0 ? 0 : r - 1;
        for (; begin < end && r < run_count && runs[r].first_vertex < end; ++r) {
            const Binding::Run& run = runs[r];
            const std::size_t first = std::max<std::size_t>(begin, run.first_vertex);
            const std::size_t last =
                std::min<std::size_t>(end, run.first_vertex + run.vertex_count);
            if (first >= last) continue;
            const std::uint32_t* chain = nullptr;
            std::size_t width = 0;
            if (run.chain != Binding::no_chain) {
                chain = chain_controls + chain_offsets[run.chain];
                width = chain_offsets[run.chain + 1] - chain_offsets[run.chain];
            }
            const std::size_t rows = width + 3;
            const std::size_t first_block = (first - run.first_vertex) / lanes;
            const std::size_t last_block = (last - 1 - run.first_vertex) / lanes;
            for (std::size_t block = first_block; block <= last_block; ++block) {
                const float* w = weights + run.weight_offset + block * rows * lanes;
                float ax[lanes] = {}, ay[lanes] = {}, az[lanes] = {};
                for (std::size_t k = 0; k < width; ++k) {
                    const float* d = control_data + 3 * std::size_t{chain[k]};
                    const float dx = d[0], dy = d[1], dz = d[2];
                    const float* wk = w + k * lanes;
                    for (int l = 0; l < lanes; ++l) {
                        ax[l] += wk[l] * dx;
                        ay[l] += wk[l] * dy;
                        az[l] += wk[l] * dz;
                    }
                }
                const float* rx = w + width * lanes;
                const float* ry = rx + lanes;
                const float* rz = ry + lanes;
                for (int l = 0; l < lanes; ++l) {
                    ax[l] += rx[l];
                    ay[l] += ry[l];
                    az[l] += rz[l];
                }
                const std::size_t block_first = run.first_vertex + block * lanes;
                const std::size_t from = std::max(first, block_first);
                const std::size_t to = std::min(last, block_first + lanes);
                for (std::size_t v = from; v < to; ++v) {
                    const std::size_t l = v - block_first;
                    out_positions[3 * v + 0] = ax[l];
                    out_positions[3 * v + 1] = ay[l];
                    out_positions[3 * v + 2] = az[l];
                }
            }
        }

        if (out_normals != nullptr) {
            // Every thread's neighbours must be in place before anyone reads them.
#pragma omp barrier
            // Whole blocks of `lanes` vertices per thread, the frames computed lane-parallel.
            const std::size_t block_count = (vertex_count + lanes - 1) / lanes;
            const std::size_t first_block = block_count * me / team;
            const std::size_t end_block = block_count * (me + 1) / team;
            const std::uint32_t* const block_offsets = b.normal_block_offsets_.data();
            const std::uint32_t* const block_slots = b.normal_block_slots_.data();
            const std::uint32_t* const fans = b.fan_entries_.data();
            const float* const coordinates = b.normal_coordinates_.data();
            // The normals are never read back here: write them past the caches (no read for
            // ownership, 12 B per vertex less traffic) when the output is 16-byte aligned.
            const bool stream = reinterpret_cast<std::uintptr_t>(out_normals) % 16 == 0;
            for (std::size_t block = first_block; block < end_block; ++block) {
                detail::FrameBlock frame;
                detail::surface_frames(out_positions, fans + block_offsets[block],
                                       block_slots[block], block * lanes, vertex_count, frame);
                // The rest normal's coordinates in the deformed frame: the frame turns with the
                // surface, so the normal does (exactly, for a rigid motion). Frame and
                // coordinates are orthonormal and unit, so the result is unit to rounding. A
                // lane without a frame holds its normal as it is.
                const float* c0 = coordinates + 3 * lanes * block;
                const float* c1 = c0 + lanes;
                const float* c2 = c1 + lanes;
                float x[lanes], y[lanes], z[lanes];
                for (int l = 0; l < lanes; ++l) {
                    const bool valid = frame.valid[l] != 0;
                    const float fx =
                        c0[l] * frame.tx[l] + c1[l] * frame.bx[l] + c2[l] * frame.nx[l];
                    const float fy =
                        c0[l] * frame.ty[l] + c1[l] * frame.by[l] + c2[l] * frame.ny[l];
                    const float fz =
                        c0[l] * frame.tz[l] + c1[l] * frame.bz[l] + c2[l] * frame.nz[l];
                    x[l] = valid ? fx : c0[l];
                    y[l] = valid ? fy : c1[l];
                    z[l] = valid ? fz : c2[l];
                }
                const std::size_t lane_end =
                    std::min<std::size_t>(lanes, vertex_count - block * lanes);
                float* out = out_normals + 3 * block * lanes;
                if (stream && lane_end == lanes) {
                    detail::stream_interleaved(x, y, z, out);
                } else {
                    for (std::size_t l = 0; l < lane_end; ++l) {
                        out[3 * l + 0] = x[l];
                        out[3 * l + 1] = y[l];
                        out[3 * l + 2] = z[l];
                    }
                }
            }
            // Streaming stores are weakly ordered: finish them before the team disbands.
            if (stream) detail::store_fence();
        }
    }
    return ok_status();
}

}  // namespace treecage
