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
// computed in double, Isa::dwidth pairs per instruction (one pair per lane: each lane's result
// depends only on its own pair), with the same formula and Isa::atan2.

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

    /// dwidth (point, triangle) pairs' unnormalised weights in double, one pair per lane: the
    /// formula of mvc_exact.cpp's general case, with the operations (and so the rounding) of the
    /// scalar per-pair code this replaced; only atan2 is the vector one (Isa::atan2). x, y, z: the
    /// pairs' points; rows: their triangles' rows of cage.triangles_double. weights[i]: the weight
    /// of the triangle's corner i.
    static void triangle_weights_double(const double* const (&rows)[dwidth], D x, D y, D z,
                                        D (&weights)[3]) {
        auto column = [&](int k) {
            D v;
            for (int j = 0; j < dwidth; ++j)
                v[j] = rows[j][k];
            return v;
        };
        const D zero{}, half_unit = D{} + 0.5, one = D{} + 1.0;
        const D xx = x * x + y * y + z * z;
        // Three passes over the edges rather than one, so that the square roots, the atan2
        // calls and the divisions of the three edges overlap (same operations, same results).
        D cx[3], cy[3], cz[3], sine[3], cosine[3], theta[3], mx{}, my{}, mz{};
        for (int i = 0; i < 3; ++i) {
            const int o = 10 * i;
            const D ex = column(o + 3), ey = column(o + 4), ez = column(o + 5);
            cx[i] = column(o) - (y * ez - z * ey);
            cy[i] = column(o + 1) - (z * ex - x * ez);
            cz[i] = column(o + 2) - (x * ey - y * ex);
            sine[i] = Isa::sqrt(cx[i] * cx[i] + cy[i] * cy[i] + cz[i] * cz[i]);
            cosine[i] =
                (column(o + 9) + xx) - (x * column(o + 6) + y * column(o + 7) + z * column(o + 8));
        }
        for (int i = 0; i < 3; ++i)
            theta[i] = Isa::atan2(sine[i], cosine[i]);
        for (int i = 0; i < 3; ++i) {
            // sine == 0: x on the edge's line, outside the edge; θ = 0 and the term vanishes.
            // (On the edge, x is within tolerance of a plane and goes to the exact path.)
            const auto positive = sine[i] > zero;
            const D half = positive ? half_unit * theta[i] / (positive ? sine[i] : one) : zero;
            mx += half * cx[i];
            my += half * cy[i];
            mz += half * cz[i];
        }
        const D det = column(30) * (column(33) - x) + column(31) * (column(34) - y) +
                      column(32) * (column(35) - z);
        const auto nonzero = det != zero;
        const D safe_det = nonzero ? det : one;
        for (int i = 0; i < 3; ++i)
            weights[i] = nonzero ? (cx[i] * mx + cy[i] * my + cz[i] * mz) / safe_det : zero;
    }

    /// The pairs collected so far: their triangle and lane; computed and added, in order, when
    /// dwidth of them are collected, and the rest at the end (padded with the last pair).
    struct DoubleBatch {
        std::uint32_t triangle[dwidth];
        int lane[dwidth];
        int count = 0;
    };

    /// Computes the batch's pairs (padding the unused lanes with its last pair) and adds their
    /// weights to the accumulators of their lanes, in the order they were collected.
    static void flush(const MvcKernelCage& cage, DoubleBatch& batch, V x, V y, V z,
                      V* accumulated) {
        const double* rows[dwidth];
        D px, py, pz;
        for (int j = 0; j < dwidth; ++j) {
            const int k = j < batch.count ? j : batch.count - 1;
            rows[j] = &cage.triangles_double[mvc_triangle_double_stride * batch.triangle[k]];
            px[j] = x[batch.lane[k]];
            py[j] = y[batch.lane[k]];
            pz[j] = z[batch.lane[k]];
        }
        D w[3];
        triangle_weights_double(rows, px, py, pz, w);
        for (int j = 0; j < batch.count; ++j) {
            const float* d = &cage.triangles[mvc_triangle_stride * batch.triangle[j]];
            std::uint32_t corner[3];
            std::memcpy(corner, d + 8, sizeof corner);
            for (int i = 0; i < 3; ++i)
                accumulated[corner[i]][batch.lane[j]] += static_cast<float>(w[i][j]);
        }
        batch.count = 0;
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
                // Face t into the slot of the face_data entry already consumed (in order).
                const std::uint32_t slot[2] = {t, unresolved};
                std::memcpy(&face_data[5 * pending_count], slot, sizeof slot);
                ++pending_count;
            }
        }
        DoubleBatch batch;
        for (std::uint32_t k = 0; k < pending_count; ++k) {
            std::uint32_t slot[2];
            std::memcpy(slot, &face_data[5 * k], sizeof slot);
            for (std::uint32_t lanes = slot[1]; lanes != 0; lanes &= lanes - 1) {
                batch.triangle[batch.count] = slot[0];
                batch.lane[batch.count] = __builtin_ctz(lanes);
                ++triangles_in_double;
                if (++batch.count == dwidth) flush(cage, batch, x, y, z, accumulated);
            }
        }
        if (batch.count != 0) flush(cage, batch, x, y, z, accumulated);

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
