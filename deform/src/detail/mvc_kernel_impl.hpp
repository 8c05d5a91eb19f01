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

    /// One triangle's (unnormalised) weights for one point, in double: the same formula.
    static void triangle_weights_double(const MvcKernelCage& cage, std::uint32_t t, const double* x,
                                        double* weights) {
        const float* d = &cage.triangles[mvc_triangle_stride * t];
        std::uint32_t corner[3], edge[3];
        std::memcpy(corner, d + 8, sizeof corner);
        std::memcpy(edge, d + 11, sizeof edge);
        const double xx = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        double c[3][3], m[3] = {0, 0, 0};
        for (int i = 0; i < 3; ++i) {
            const double* e = &cage.edges_double[10 * edge[i]];
            c[i][0] = e[0] - (x[1] * e[5] - x[2] * e[4]);
            c[i][1] = e[1] - (x[2] * e[3] - x[0] * e[5]);
            c[i][2] = e[2] - (x[0] * e[4] - x[1] * e[3]);
            const double sine =
                __builtin_sqrt(c[i][0] * c[i][0] + c[i][1] * c[i][1] + c[i][2] * c[i][2]);
            const double cosine = (e[9] + xx) - (x[0] * e[6] + x[1] * e[7] + x[2] * e[8]);
            const double half = sine > 0 ? 0.5 * __builtin_atan2(sine, cosine) / sine : 0.0;
            for (int k = 0; k < 3; ++k)
                m[k] += d[5 + i] * half * c[i][k];
        }
        const double* n = &cage.normals_double[3 * t];
        const double* p0 = &cage.vertices_double[3 * corner[0]];
        const double det = n[0] * (p0[0] - x[0]) + n[1] * (p0[1] - x[1]) + n[2] * (p0[2] - x[2]);
        for (int i = 0; i < 3; ++i)
            weights[i] = det != 0.0
                             ? d[5 + i] * (c[i][0] * m[0] + c[i][1] * m[1] + c[i][2] * m[2]) / det
                             : 0.0;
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
        for (std::uint32_t k = 0; k < pending_count; ++k) {
            std::uint32_t slot[2];
            std::memcpy(slot, &face_data[5 * k], sizeof slot);
            const std::uint32_t t = slot[0];
            for (std::uint32_t lanes = slot[1]; lanes != 0; lanes &= lanes - 1) {
                const int l = __builtin_ctz(lanes);
                const double point[3] = {x[l], y[l], z[l]};
                double w[3];
                triangle_weights_double(cage, t, point, w);
                ++triangles_in_double;
                const float* d = &cage.triangles[mvc_triangle_stride * t];
                std::uint32_t corner[3];
                std::memcpy(corner, d + 8, sizeof corner);
                for (int i = 0; i < 3; ++i)
                    accumulated[corner[i]][l] += static_cast<float>(w[i]);
            }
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
