#pragma once
// The body of the vectorised float kernel, a template over the instruction set. Include it only
// from a kernel translation unit, after its standard headers and inside its target pragma, so
// that everything here is compiled for that instruction set and nothing leaks to other code
// (all of it has internal linkage).
//
// The formulation is the one of mvc_exact.cpp (see there), per lane:
//   per edge:   Cₑ = P − x×E, θₑ = atan2(|Cₑ|, aⱼ·aₖ), gₑ = ½θₑ Cₑ/|Cₑ|;
//   per face:   m = Σ sᵢ g_eᵢ, D = N·p₀ − N·x, wᵥᵢ += sᵢ (C_eᵢ·m) / D.
//   per vertex: nothing but the accumulator (dᵥ is never needed).
// Rounding estimate: |δm| ≲ ε Σₑ rₑ with rₑ = θₑ(|P| + |x||E|)/|Cₑ| + θₑ (the error of Cₑ's
// direction times θₑ, plus θₑ's own), so |δwᵢ| ≲ ε |Cᵢ| Σ r / |D|; summed over the face's
// corners and over faces it bounds the error of the weights, and is compared with Σ w.
// The (point, triangle) pairs whose estimate is too large for float are collected per block and
// computed in double (double_pass), with the same formula and Isa::atan2, in two steps: the
// (edge, lane) terms Cₑ and ½θₑ/|Cₑ| that these pairs need, each once (an edge serves both its
// triangles), Isa::dwidth of them per instruction; then each pending triangle for its lanes,
// Isa::dwidth lanes per instruction. Every SIMD lane's result depends only on its own inputs,
// so results do not depend on the batching, on the other points of the block or on the thread
// count. The operations are those of the per-pair code this replaced, but for one division by
// the determinant per pair instead of three (a last-bit change in double that the rounding to
// float hides: the same float weights, bit for bit, on 1.8M checked points).

#include <cstdint>
#include <cstring>

#include "mvc_kernel.hpp"

namespace treecage::detail {
namespace {

/// atan(t)/t ≈ P(t²) on t ∈ [0, 1] (Chebyshev fit, relative error 1.3e-7 evaluated in float).
constexpr float atan_coefficients[] = {
    0.002766283501762026f, -0.01573124912218365f, 0.04213762358919304f,
    -0.07456854826004547f, 0.10618370636953849f,  -0.14197797794085124f,
    0.19991872029109073f,  -0.33333036709286273f, 0.9999999817886557f};

template <class Isa>
struct MvcKernel {
    using V = typename Isa::V;
    using M = typename Isa::M;  // lane masks (all bits set = true)
    static constexpr int width = Isa::width;
    using D = typename Isa::D;  // doubles, dwidth lanes
    static constexpr int dwidth = Isa::dwidth;

    static V splat(float value) { return V{} + value; }
    static V load(const float* p) {
        V v;
        std::memcpy(&v, p, sizeof v);
        return v;
    }
    static V abs(V v) {
        M bits;
        std::memcpy(&bits, &v, sizeof v);
        bits &= 0x7fffffff;
        std::memcpy(&v, &bits, sizeof v);
        return v;
    }
    static V select(M mask, V yes, V no) { return mask ? yes : no; }
    static V min(V a, V b) { return a < b ? a : b; }
    static V max(V a, V b) { return a > b ? a : b; }
    static V fma(V a, V b, V c) { return Isa::fma(a, b, c); }

    /// θ = atan2(y, x) for y ≥ 0, in [0, π], and θ/y (0 when y = 0), with one division.
    static void angle(V y, V x, V& theta, V& theta_over_y) {
        const V ax = abs(x);
        const V lo = min(y, ax), hi = max(y, ax);
        // Both factors ≥ 1e-18 so that their product stays a normal float.
        const V safe_y = max(y, splat(1e-18f)), safe_hi = max(hi, splat(1e-18f));
        const V inverse = splat(1.0f) / (safe_hi * safe_y);
        const V t = lo * safe_y * inverse;  // lo / hi
        const V u = t * t;
        V p = splat(atan_coefficients[0]);
        for (int i = 1; i < 9; ++i)
            p = fma(p, u, splat(atan_coefficients[i]));
        V a = p * t;
        a = select(y > ax, splat(1.57079632679489662f) - a, a);
        theta = select(x < 0, splat(3.14159265358979324f) - a, a);
        theta_over_y = theta * safe_hi * inverse;
    }

    /// For each lane mask of up to 8 lanes, its lanes in increasing order (then zeros), so that
    /// a mask's (item, lane) entries are written without a branch per lane.
    struct LaneLists {
        std::uint32_t lanes[256][8] = {};
        constexpr LaneLists() {
            for (int mask = 0; mask < 256; ++mask) {
                int count = 0;
                for (int l = 0; l < 8; ++l)
                    if (mask >> l & 1) lanes[mask][count++] = static_cast<std::uint32_t>(l);
            }
        }
    };
    static constexpr LaneLists lane_lists{};

    /// Appends the entries item << 4 | lane for the lanes of `mask`; returns the new count.
    /// Writes width entries whatever the mask (room for them is reserved).
    static int append(std::uint32_t* entries, int count, std::uint32_t item, std::uint32_t mask) {
        M lanes;  // width 32-bit lanes
        static_assert(sizeof lanes == width * sizeof(std::uint32_t));
        std::memcpy(&lanes, lane_lists.lanes[mask], sizeof lanes);
        lanes |= static_cast<std::int32_t>(item << 4);
        std::memcpy(entries + count, &lanes, sizeof lanes);
        return count + __builtin_popcount(mask);
    }

    /// The double pass's working memory, inside the block's scratch (see double_scratch).
    struct DoubleScratch {
        double* point;        ///< width records of 4: x, y, z, x·x of each lane, in double
        double* point_lanes;  ///< the same as 4 rows of width lanes
        /// #E×4×width: Cₑ = P − x×E (3 rows) and ½θₑ/|Cₑ| (1 row) of edge e (in its stored
        /// direction) in lane l at [(4e + row)·width + l], for the (edge, lane) pairs that some
        /// pending triangle needs (other lanes hold stale values, never used).
        double* edge;
        std::uint32_t* edge_lanes;  ///< #E: lanes whose edge terms are still to be listed
        /// width·#E + width entries: edge << 4 | lane.
        std::uint32_t* entries;
    };

    /// Where the double pass's working memory lies in the block's scratch (after the float
    /// pass's; see mvc_kernel_scratch_floats).
    static DoubleScratch double_scratch(const MvcKernelCage& cage, float* scratch) {
        float* end =
            scratch + static_cast<std::size_t>(width) *
                          (cage.vertex_count + 8u * cage.edge_count + 5u * cage.triangle_count);
        DoubleScratch work;
        work.edge = reinterpret_cast<double*>(end);
        work.point = work.edge + static_cast<std::size_t>(4 * width) * cage.edge_count;
        work.point_lanes = work.point + 4 * width;
        work.edge_lanes = reinterpret_cast<std::uint32_t*>(work.point_lanes + 4 * width);
        work.entries = work.edge_lanes + cage.edge_count;
        return work;
    }

    /// (edge, lane) entries per call of edge_terms_double: `edge_groups` batches of dwidth, so
    /// that the batches' square roots, atan2 calls and divisions overlap (each lane's result
    /// depends only on its own entry, so the grouping changes no result).
    static constexpr int edge_groups = 3;

    /// count ≤ edge_groups·dwidth (edge, lane) entries in double: Cₑ = P − x×E, θₑ =
    /// atan2(|Cₑ|, aⱼ·aₖ) with aⱼ·aₖ = pⱼ·pₖ + x·x − x·S, and ½θₑ/|Cₑ| (0 when |Cₑ| = 0: x on
    /// the edge's line, outside the edge, where θ = 0 and the term vanishes; on the edge x is
    /// within tolerance of a plane and goes to the exact path). Written to scratch.edge.
    static void edge_terms_double(const MvcKernelCage& cage, const std::uint32_t* entries,
                                  int count, const DoubleScratch& scratch) {
        constexpr int n = edge_groups * dwidth;
        const double *point[n], *p[n], *e[n], *s[n];
        for (int j = 0; j < n; ++j) {
            const std::uint32_t entry = entries[j < count ? j : count - 1];
            point[j] = &scratch.point[4 * (entry & 15u)];
            p[j] = &cage.edges_double[mvc_edge_double_stride * (entry >> 4)];
            e[j] = p[j] + 4;
            s[j] = p[j] + 8;
        }
        const D zero{}, half_unit = D{} + 0.5, one = D{} + 1.0;
        D cx[edge_groups], cy[edge_groups], cz[edge_groups], sine[edge_groups], cosine[edge_groups],
            theta[edge_groups];
        for (int g = 0; g < edge_groups; ++g) {
            D x[4], pp[4], ee[4], ss[4];
            Isa::columns(point + g * dwidth, x);  // x, y, z, x·x
            Isa::columns(p + g * dwidth, pp);     // P, pⱼ·pₖ
            Isa::columns(e + g * dwidth, ee);     // E
            Isa::columns(s + g * dwidth, ss);     // S
            cx[g] = pp[0] - (x[1] * ee[2] - x[2] * ee[1]);
            cy[g] = pp[1] - (x[2] * ee[0] - x[0] * ee[2]);
            cz[g] = pp[2] - (x[0] * ee[1] - x[1] * ee[0]);
            sine[g] = Isa::sqrt(cx[g] * cx[g] + cy[g] * cy[g] + cz[g] * cz[g]);  // |aⱼ||aₖ|sinθ
            cosine[g] = (pp[3] + x[3]) - (x[0] * ss[0] + x[1] * ss[1] + x[2] * ss[2]);
        }
        for (int g = 0; g < edge_groups; ++g)
            theta[g] = Isa::atan2(sine[g], cosine[g]);
        for (int g = 0; g < edge_groups; ++g) {
            const auto positive = sine[g] > zero;
            const D half = positive ? half_unit * theta[g] / (positive ? sine[g] : one) : zero;
            for (int j = 0; j < dwidth && g * dwidth + j < count; ++j) {
                const std::uint32_t entry = entries[g * dwidth + j];
                double* out = &scratch.edge[4 * (entry >> 4) * width + (entry & 15u)];
                out[0] = cx[g][j];
                out[width] = cy[g][j];
                out[2 * width] = cz[g][j];
                out[3 * width] = half[j];
            }
        }
    }

    /// dwidth doubles from p.
    static D load_double(const double* p) {
        D v;
        std::memcpy(&v, p, sizeof v);
        return v;
    }

    /// Triangle t's weights in double for the lanes of `lanes`, from its edges' terms (signed
    /// by the triangle's direction): m = Σᵢ sᵢ ½θᵢ Cᵢ/|Cᵢ|, wᵢ = sᵢ Cᵢ·m / det(a₀, a₁, a₂), added
    /// to the float accumulators of those lanes. The lanes are computed dwidth at a time, each
    /// group only if one of its lanes is asked for.
    static void triangle_weights_double(const MvcKernelCage& cage, std::uint32_t t,
                                        std::uint32_t lanes, const DoubleScratch& scratch,
                                        V* accumulated) {
        const double* row = &cage.triangles_double[mvc_triangle_double_stride * t];
        const float* d = &cage.triangles[mvc_triangle_stride * t];
        std::uint32_t corner[3], edge[3];
        std::memcpy(corner, d + 8, sizeof corner);
        std::memcpy(edge, d + 11, sizeof edge);
        const D zero{}, one = D{} + 1.0;
        V w[3] = {};
        constexpr std::uint32_t group_lanes = (1u << dwidth) - 1u;
        for (int h = 0; h < width / dwidth; ++h) {
            if ((lanes >> (h * dwidth) & group_lanes) == 0) continue;
            const double* point = scratch.point_lanes + h * dwidth;
            const D x = load_double(point), y = load_double(point + width),
                    z = load_double(point + 2 * width);
            D cx[3], cy[3], cz[3], mx{}, my{}, mz{};
            for (int i = 0; i < 3; ++i) {
                const double* g = &scratch.edge[4 * edge[i] * width + h * dwidth];
                const double sign = row[8 + i];  // ±1: exact
                cx[i] = sign * load_double(g);
                cy[i] = sign * load_double(g + width);
                cz[i] = sign * load_double(g + 2 * width);
                const D half = load_double(g + 3 * width);
                mx += half * cx[i];
                my += half * cy[i];
                mz += half * cz[i];
            }
            const D det = row[0] * (row[4] - x) + row[1] * (row[5] - y) + row[2] * (row[6] - z);
            const auto nonzero = det != zero;
            const D inverse = one / (nonzero ? det : one);
            for (int i = 0; i < 3; ++i) {
                const D wi = nonzero ? (cx[i] * mx + cy[i] * my + cz[i] * mz) * inverse : zero;
                w[i] = Isa::insert_floats(w[i], wi, h);
            }
        }
        const M chosen = ((M{} + static_cast<std::int32_t>(lanes)) & Isa::lane_bit) != 0;
        for (int i = 0; i < 3; ++i)
            accumulated[corner[i]] =
                select(chosen, accumulated[corner[i]] + w[i], accumulated[corner[i]]);
    }

    /// The double pass over the pending (triangle, lanes) entries: first the terms of every
    /// (edge, lane) pair they need, once each (an edge serves both its triangles), then the
    /// triangles' weights in triangle order.
    static void double_pass(const MvcKernelCage& cage, const std::uint32_t* pending,
                            std::uint32_t pending_count, V x, V y, V z,
                            const DoubleScratch& scratch, V* accumulated) {
        for (int l = 0; l < width; ++l) {
            double* point = &scratch.point[4 * l];
            point[0] = x[l];
            point[1] = y[l];
            point[2] = z[l];
            point[3] = point[0] * point[0] + point[1] * point[1] + point[2] * point[2];
            for (int c = 0; c < 3; ++c)
                scratch.point_lanes[c * width + l] = point[c];
        }
        // pending[2k]: a triangle, pending[2k + 1]: its lanes.
        auto edges = [&](std::uint32_t k, std::uint32_t(&edge)[3]) {
            std::memcpy(edge, &cage.triangles[mvc_triangle_stride * pending[2 * k] + 11],
                        sizeof edge);
        };
        // edge_lanes is all zero here: zero-filled with the scratch, and zeroed again below
        // for every edge it lists.
        for (std::uint32_t k = 0; k < pending_count; ++k) {
            std::uint32_t edge[3];
            edges(k, edge);
            for (std::uint32_t e : edge)
                scratch.edge_lanes[e] |= pending[2 * k + 1];
        }
        int count = 0;
        for (std::uint32_t k = 0; k < pending_count; ++k) {
            std::uint32_t edge[3];
            edges(k, edge);
            for (std::uint32_t e : edge) {
                count = append(scratch.entries, count, e, scratch.edge_lanes[e]);
                scratch.edge_lanes[e] = 0;  // listed once
            }
        }
        constexpr int edge_step = edge_groups * dwidth;
        for (int j = 0; j < count; j += edge_step)
            edge_terms_double(cage, scratch.entries + j,
                              count - j < edge_step ? count - j : edge_step, scratch);
        for (std::uint32_t k = 0; k < pending_count; ++k)
            triangle_weights_double(cage, pending[2 * k], pending[2 * k + 1], scratch, accumulated);
    }

    static std::uint32_t block(const MvcKernelCage& cage, const float* points, float* rows,
                               std::uint32_t valid, float* scratch,
                               std::uint64_t& triangles_in_double) {
        const std::uint32_t vertex_count = cage.vertex_count;
        const V x = load(points), y = load(points + width), z = load(points + 2 * width);
        V* accumulated = reinterpret_cast<V*>(scratch);
        V* edge_data = accumulated + vertex_count;  // per edge: C (3), g (3), |C|, r
        const V xx = fma(x, x, fma(y, y, z * z));
        const V x_length = Isa::sqrt(xx);

        for (std::uint32_t v = 0; v < vertex_count; ++v)
            accumulated[v] = V{};

        for (std::uint32_t e = 0; e < cage.edge_count; ++e) {
            const float* d = &cage.edges[mvc_edge_stride * e];
            const V ex = splat(d[3]), ey = splat(d[4]), ez = splat(d[5]);
            // C = P − x×E
            const V cx = splat(d[0]) - fma(y, ez, -(z * ey));
            const V cy = splat(d[1]) - fma(z, ex, -(x * ez));
            const V cz = splat(d[2]) - fma(x, ey, -(y * ex));
            const V sine = Isa::sqrt(fma(cx, cx, fma(cy, cy, cz * cz)));  // |aⱼ||aₖ| sin θ
            const V cosine =
                (splat(d[9]) + xx) - fma(x, splat(d[6]), fma(y, splat(d[7]), z * splat(d[8])));
            V theta, theta_over_sine;
            angle(sine, cosine, theta, theta_over_sine);
            const V half = splat(0.5f) * theta_over_sine;
            V* out = &edge_data[8 * e];
            out[0] = cx;
            out[1] = cy;
            out[2] = cz;
            out[3] = half * cx;
            out[4] = half * cy;
            out[5] = half * cz;
            out[6] = sine;
            out[7] = fma(theta_over_sine, fma(x_length, splat(d[11]), splat(d[10])), theta);
        }

        // Faces, pass 1: mean vector, 1/D, rounding estimate and total weight Σᵢwᵢ = N·m/D.
        V* face_data = edge_data + 8 * cage.edge_count;  // per face: m (3), 1/D, estimate
        V total_estimate{};
        M near{};
        for (std::uint32_t t = 0; t < cage.triangle_count; ++t) {
            const float* d = &cage.triangles[mvc_triangle_stride * t];
            std::uint32_t edge[3];
            std::memcpy(edge, d + 11, sizeof edge);
            const V* g0 = &edge_data[8 * edge[0]];
            const V* g1 = &edge_data[8 * edge[1]];
            const V* g2 = &edge_data[8 * edge[2]];
            const V s0 = splat(d[5]), s1 = splat(d[6]), s2 = splat(d[7]);
            const V mx = fma(s2, g2[3], fma(s1, g1[3], s0 * g0[3]));
            const V my = fma(s2, g2[4], fma(s1, g1[4], s0 * g0[4]));
            const V mz = fma(s2, g2[5], fma(s1, g1[5], s0 * g0[5]));
            const V nx = splat(d[0]), ny = splat(d[1]), nz = splat(d[2]);
            const V det = splat(d[3]) - fma(nx, x, fma(ny, y, nz * z));
            near |= abs(det) <= splat(d[4]);
            const V inverse = splat(1.0f) / det;
            V* out = &face_data[5 * t];
            out[0] = mx;
            out[1] = my;
            out[2] = mz;
            out[3] = inverse;
            out[4] = (g0[6] + g1[6] + g2[6]) * (g0[7] + g1[7] + g2[7]) * abs(inverse);
            total_estimate = fma(fma(nx, mx, fma(ny, my, nz * mz)), inverse, total_estimate);
        }

        // Faces, pass 2: accumulate the weights of the faces float resolves; note the others
        // (nearly edge-on from the point: m and D both nearly vanish) for double.
        constexpr float epsilon = 1.1920929e-7f;  // float rounding unit
        const V face_limit = abs(total_estimate) * splat(cage.triangle_accuracy_target / epsilon);
        V noise{};
        std::uint32_t pending_count = 0;
        const std::uint32_t valid_lanes = (1u << valid) - 1u;
        for (std::uint32_t t = 0; t < cage.triangle_count; ++t) {
            const float* d = &cage.triangles[mvc_triangle_stride * t];
            std::uint32_t corner[3], edge[3];
            std::memcpy(corner, d + 8, sizeof corner);
            std::memcpy(edge, d + 11, sizeof edge);
            const V* f = &face_data[5 * t];
            const M resolved = f[4] <= face_limit;  // false for NaN too
            const V inverse = select(resolved, f[3], V{});
            noise += select(resolved, f[4], V{});
            const V mx = f[0], my = f[1], mz = f[2];
            for (int i = 0; i < 3; ++i) {
                const V* c = &edge_data[8 * edge[i]];
                accumulated[corner[i]] = fma(fma(c[0], mx, fma(c[1], my, c[2] * mz)),
                                             splat(d[5 + i]) * inverse, accumulated[corner[i]]);
            }
            const std::uint32_t unresolved = ~Isa::lane_bits(resolved) & valid_lanes;
            if (unresolved != 0) {
                // (t, lanes) into the pending list at the start of face_data, over entries
                // already consumed (8 bytes per entry, ≤ 8t + 8 < 20·width·(t + 1)).
                const std::uint32_t slot[2] = {t, unresolved};
                std::memcpy(reinterpret_cast<std::uint32_t*>(face_data) + 2 * pending_count, slot,
                            sizeof slot);
                ++pending_count;
                triangles_in_double += static_cast<std::uint64_t>(__builtin_popcount(unresolved));
            }
        }
        if (pending_count != 0) {
            const DoubleScratch work = double_scratch(cage, scratch);
            double_pass(cage, reinterpret_cast<const std::uint32_t*>(face_data), pending_count, x,
                        y, z, work, accumulated);
        }

        V total{};
        for (std::uint32_t v = 0; v < vertex_count; ++v)
            total += accumulated[v];
        // Not (estimate < target): NaN and infinity are recomputed too.
        const M accurate = noise * splat(epsilon) < splat(cage.point_accuracy_target) * abs(total);
        const M redo = near | ~accurate;
        const V inverse_total = splat(1.0f) / total;
        float scale[width];
        std::memcpy(scale, &inverse_total, sizeof scale);
        for (std::uint32_t v = 0; v < vertex_count; ++v) {
            float lanes[width];
            std::memcpy(lanes, &accumulated[v], sizeof lanes);
            for (std::uint32_t l = 0; l < valid; ++l)
                rows[l * vertex_count + v] = lanes[l] * scale[l];
        }
        return Isa::lane_bits(redo) & valid_lanes;
    }
};

}  // namespace
}  // namespace treecage::detail
