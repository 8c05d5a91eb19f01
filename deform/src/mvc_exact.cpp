// The careful scalar mean value coordinates in double: the reference for the vectorised float
// kernel, the double API, and the fallback for points near the boundary.
//
// Formulation (vector form of Ju, Schaefer & Warren 2005, without normalising the aᵢ): with
// aᵢ = pᵢ − x, each edge (j,k) stores Cₑ = aⱼ × aₖ and θₑ = atan2(|Cₑ|, aⱼ·aₖ) (the angle it
// subtends at x). A triangle's mean vector is m = ½ Σᵢ θᵢ Cᵢ/|Cᵢ| over its three edges (signed by
// the triangle's direction), and its weights are the unique wᵢ with Σ wᵢ aᵢ = m, by Cramer's
// rule: wᵢ = Cᵢ·m / det(a₀,a₁,a₂). Since each edge term appears in its two triangles with
// opposite signs, Σ_T m_T = 0 holds by construction, which is linear precision.

#include <algorithm>
#include <cassert>
#include <cmath>
#include <map>
#include <utility>

#include "detail/mvc_cage.hpp"

namespace treecage::detail {

MvcCage build_mvc_cage(std::span<const double> cage_vertices,
                       std::span<const std::uint32_t> cage_triangles) {
    MvcCage cage;
    cage.vertex_count = static_cast<std::uint32_t>(cage_vertices.size() / 3);
    cage.triangle_count = static_cast<std::uint32_t>(cage_triangles.size() / 3);
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (std::uint32_t v = 0; v < cage.vertex_count; ++v)
        for (int c = 0; c < 3; ++c) {
            lo[c] = std::min(lo[c], cage_vertices[3 * v + c]);
            hi[c] = std::max(hi[c], cage_vertices[3 * v + c]);
        }
    double size2 = 0;
    for (int c = 0; c < 3; ++c) {
        cage.centre[c] = 0.5 * (lo[c] + hi[c]);
        size2 += (hi[c] - lo[c]) * (hi[c] - lo[c]);
    }
    cage.size = std::sqrt(size2);
    cage.vertices.resize(3 * cage.vertex_count);
    for (std::uint32_t v = 0; v < cage.vertex_count; ++v)
        for (int c = 0; c < 3; ++c)
            cage.vertices[3 * v + c] = cage_vertices[3 * v + c] - cage.centre[c];

    cage.triangle_vertices.assign(cage_triangles.begin(), cage_triangles.end());
    cage.triangle_edges.resize(3 * cage.triangle_count);
    cage.triangle_edge_signs.resize(3 * cage.triangle_count);
    cage.triangle_normals.resize(3 * cage.triangle_count);
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> edge_of;
    for (std::uint32_t t = 0; t < cage.triangle_count; ++t) {
        const std::uint32_t* tv = &cage_triangles[3 * t];
        for (int i = 0; i < 3; ++i) {
            const std::uint32_t from = tv[(i + 1) % 3], to = tv[(i + 2) % 3];
            const auto key = std::minmax(from, to);
            auto [it, inserted] = edge_of.try_emplace({key.first, key.second}, cage.edge_count);
            if (inserted) {
                cage.edge_vertices.push_back(from);
                cage.edge_vertices.push_back(to);
                ++cage.edge_count;
            }
            cage.triangle_edges[3 * t + i] = it->second;
            cage.triangle_edge_signs[3 * t + i] =
                cage.edge_vertices[2 * it->second] == from ? 1.0 : -1.0;
        }
        const double* p0 = &cage.vertices[3 * tv[0]];
        const double* p1 = &cage.vertices[3 * tv[1]];
        const double* p2 = &cage.vertices[3 * tv[2]];
        const double e1[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
        const double e2[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
        double* n = &cage.triangle_normals[3 * t];
        n[0] = e1[1] * e2[2] - e1[2] * e2[1];
        n[1] = e1[2] * e2[0] - e1[0] * e2[2];
        n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    }
    cage.edge_terms.resize(10 * cage.edge_count);
    for (std::uint32_t e = 0; e < cage.edge_count; ++e) {
        const double* pj = &cage.vertices[3 * cage.edge_vertices[2 * e]];
        const double* pk = &cage.vertices[3 * cage.edge_vertices[2 * e + 1]];
        double* out = &cage.edge_terms[10 * e];
        out[0] = pj[1] * pk[2] - pj[2] * pk[1];
        out[1] = pj[2] * pk[0] - pj[0] * pk[2];
        out[2] = pj[0] * pk[1] - pj[1] * pk[0];
        for (int c = 0; c < 3; ++c) {
            out[3 + c] = pk[c] - pj[c];
            out[6 + c] = pk[c] + pj[c];
        }
        out[9] = pj[0] * pk[0] + pj[1] * pk[1] + pj[2] * pk[2];
    }
    return cage;
}

namespace {

inline double dot(const double* a, const double* b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

inline void cross(const double* a, const double* b, double* out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

}  // namespace

void mvc_point_exact(const MvcCage& cage, const double x[3], double tolerance, double* weights,
                     double* scratch) {
    const std::uint32_t vertex_count = cage.vertex_count;
    double* a = scratch;                                   // #C×3: pᵢ − x
    double* edge_cross = a + 3 * vertex_count;             // #E×3: Cₑ
    double* edge_mean = edge_cross + 3 * cage.edge_count;  // #E×3: ½θₑ Cₑ/|Cₑ|
    double* skip = edge_mean + 3 * cage.edge_count;        // #T: 1 = plane contains x
    std::fill(weights, weights + vertex_count, 0.0);

    // At a vertex: that vertex alone.
    std::int64_t nearest = -1;
    double nearest_d2 = tolerance * tolerance;
    for (std::uint32_t v = 0; v < vertex_count; ++v) {
        for (int c = 0; c < 3; ++c)
            a[3 * v + c] = cage.vertices[3 * v + c] - x[c];
        const double d2 = dot(&a[3 * v], &a[3 * v]);
        if (d2 <= nearest_d2) {
            nearest = v;
            nearest_d2 = d2;
        }
    }
    if (nearest >= 0) {
        weights[nearest] = 1.0;
        return;
    }

    // In a triangle's plane: on the triangle (or its edges) -> barycentric coordinates of the
    // projection (on an edge they reduce to linear interpolation of its ends); outside it ->
    // the triangle contributes nothing.
    for (std::uint32_t t = 0; t < cage.triangle_count; ++t) {
        const double* n = &cage.triangle_normals[3 * t];
        const std::uint32_t* tv = &cage.triangle_vertices[3 * t];
        const double n_length = std::sqrt(dot(n, n));
        const double height = dot(n, &a[3 * tv[0]]) / n_length;
        skip[t] = 0.0;
        if (std::abs(height) > tolerance) continue;
        double barycentric[3];
        bool inside = true;
        for (int i = 0; i < 3; ++i) {
            const double* aj = &a[3 * tv[(i + 1) % 3]];
            const double* ak = &a[3 * tv[(i + 2) % 3]];
            double c[3];
            cross(aj, ak, c);
            // sin θᵢ·dᵢ₋₁·dᵢ₊₁, signed: twice the area of the sub-triangle opposite corner i.
            barycentric[i] = dot(n, c) / n_length;
            const double edge[3] = {ak[0] - aj[0], ak[1] - aj[1], ak[2] - aj[2]};
            const double distance_to_edge_line = barycentric[i] / std::sqrt(dot(edge, edge));
            if (distance_to_edge_line < -tolerance) inside = false;
        }
        if (inside) {
            double sum = 0.0;
            for (double& b : barycentric) {
                b = std::max(b, 0.0);
                sum += b;
            }
            for (int i = 0; i < 3; ++i)
                weights[tv[i]] = barycentric[i] / sum;
            return;
        }
        skip[t] = 1.0;
    }

    const double xx = dot(x, x);
    for (std::uint32_t e = 0; e < cage.edge_count; ++e) {
        const double* terms = &cage.edge_terms[10 * e];
        double x_cross_e[3];
        cross(x, terms + 3, x_cross_e);
        double* c = &edge_cross[3 * e];
        for (int k = 0; k < 3; ++k)
            c[k] = terms[k] - x_cross_e[k];                         // aⱼ × aₖ
        const double sine = std::sqrt(dot(c, c));                   // |aⱼ||aₖ| sin θ
        const double cosine = (terms[9] + xx) - dot(x, terms + 6);  // aⱼ · aₖ
        const double theta = std::atan2(sine, cosine);
        // sine == 0: x on the edge's line. Outside the edge θ = 0 and the term vanishes; on the
        // edge it was handled above.
        const double factor = sine > 0.0 ? 0.5 * theta / sine : 0.0;
        for (int k = 0; k < 3; ++k)
            edge_mean[3 * e + k] = factor * c[k];
    }

    for (std::uint32_t t = 0; t < cage.triangle_count; ++t) {
        if (skip[t] != 0.0) continue;
        const std::uint32_t* tv = &cage.triangle_vertices[3 * t];
        const std::uint32_t* te = &cage.triangle_edges[3 * t];
        const double* ts = &cage.triangle_edge_signs[3 * t];
        double m[3];
        for (int k = 0; k < 3; ++k)
            m[k] = ts[0] * edge_mean[3 * te[0] + k] + ts[1] * edge_mean[3 * te[1] + k] +
                   ts[2] * edge_mean[3 * te[2] + k];
        const double det = dot(&cage.triangle_normals[3 * t], &a[3 * tv[0]]);  // det(a₀,a₁,a₂)
        const double inverse = 1.0 / det;
        for (int i = 0; i < 3; ++i)
            weights[tv[i]] += ts[i] * dot(&edge_cross[3 * te[i]], m) * inverse;
    }

    double sum = 0.0;
    for (std::uint32_t v = 0; v < vertex_count; ++v)
        sum += weights[v];
    const double inverse = 1.0 / sum;
    for (std::uint32_t v = 0; v < vertex_count; ++v)
        weights[v] *= inverse;
}

}  // namespace treecage::detail
