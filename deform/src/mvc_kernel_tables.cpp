// The float kernel's per-cage tables (see detail/mvc_kernel.hpp for their layout).

#include <cmath>
#include <cstring>

#include "detail/mvc_cage.hpp"
#include "detail/mvc_kernel.hpp"

namespace treecage::detail {

namespace {

float bits_as_float(std::uint32_t bits) {
    float value;
    std::memcpy(&value, &bits, sizeof value);
    return value;
}

}  // namespace

void build_mvc_kernel_tables(const MvcCage& cage, float triangle_accuracy_target,
                             float point_accuracy_target, MvcKernelTables& tables) {
    const double scale = 1.0 / cage.size;
    std::vector<double> p(cage.vertices.size());
    for (std::size_t i = 0; i < p.size(); ++i)
        p[i] = cage.vertices[i] * scale;
    tables.vertices.assign(p.begin(), p.end());
    tables.edges_double.assign(static_cast<std::size_t>(mvc_edge_double_stride) * cage.edge_count,
                               0.0);
    tables.edges.resize(static_cast<std::size_t>(mvc_edge_stride) * cage.edge_count);
    for (std::uint32_t e = 0; e < cage.edge_count; ++e) {
        const double* pj = &p[3 * cage.edge_vertices[2 * e]];
        const double* pk = &p[3 * cage.edge_vertices[2 * e + 1]];
        const double terms[12] = {pj[1] * pk[2] - pj[2] * pk[1],
                                  pj[2] * pk[0] - pj[0] * pk[2],
                                  pj[0] * pk[1] - pj[1] * pk[0],
                                  pk[0] - pj[0],
                                  pk[1] - pj[1],
                                  pk[2] - pj[2],
                                  pk[0] + pj[0],
                                  pk[1] + pj[1],
                                  pk[2] + pj[2],
                                  pj[0] * pk[0] + pj[1] * pk[1] + pj[2] * pk[2],
                                  0,
                                  0};
        float* out = &tables.edges[mvc_edge_stride * e];
        double* out_double = &tables.edges_double[mvc_edge_double_stride * e];
        for (int i = 0; i < 10; ++i)
            out[i] = static_cast<float>(terms[i]);
        for (int c = 0; c < 3; ++c) {
            out_double[c] = terms[c];          // P
            out_double[4 + c] = terms[3 + c];  // E
            out_double[8 + c] = terms[6 + c];  // S
        }
        out_double[3] = terms[9];  // pⱼ·pₖ
        out[10] = static_cast<float>(
            std::sqrt(terms[0] * terms[0] + terms[1] * terms[1] + terms[2] * terms[2]));
        out[11] = static_cast<float>(
            std::sqrt(terms[3] * terms[3] + terms[4] * terms[4] + terms[5] * terms[5]));
    }
    tables.triangles.assign(static_cast<std::size_t>(mvc_triangle_stride) * cage.triangle_count,
                            0.0f);
    tables.triangles_double.assign(
        static_cast<std::size_t>(mvc_triangle_double_stride) * cage.triangle_count, 0.0);
    for (std::uint32_t t = 0; t < cage.triangle_count; ++t) {
        const std::uint32_t* tv = &cage.triangle_vertices[3 * t];
        const double* p0 = &p[3 * tv[0]];
        const double* n = &cage.triangle_normals[3 * t];
        const double normal[3] = {n[0] * scale * scale, n[1] * scale * scale, n[2] * scale * scale};
        float* out = &tables.triangles[mvc_triangle_stride * t];
        double* row = &tables.triangles_double[mvc_triangle_double_stride * t];
        for (int c = 0; c < 3; ++c) {
            out[c] = static_cast<float>(normal[c]);
            row[c] = normal[c];
            row[4 + c] = p0[c];
            // Reversing the stored edge j→k negates P and E (exactly), so C = P − x×E comes out
            // negated and θ is unchanged: the triangle's terms are the edge's times its sign.
            row[8 + c] = cage.triangle_edge_signs[3 * t + c];
        }
        out[3] = static_cast<float>(normal[0] * p0[0] + normal[1] * p0[1] + normal[2] * p0[2]);
        // |det| ≤ tolerance·|N| ⇔ within tolerance (in cage diagonals) of the triangle's plane.
        out[4] = static_cast<float>(
            boundary_tolerance_float *
            std::sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2]));
        for (int i = 0; i < 3; ++i) {
            out[5 + i] = static_cast<float>(cage.triangle_edge_signs[3 * t + i]);
            out[8 + i] = bits_as_float(tv[i]);
            out[11 + i] = bits_as_float(cage.triangle_edges[3 * t + i]);
        }
    }
    MvcKernelCage& k = tables.cage;
    k.vertex_count = cage.vertex_count;
    k.edge_count = cage.edge_count;
    k.triangle_count = cage.triangle_count;
    k.vertices = tables.vertices.data();
    k.edges = tables.edges.data();
    k.triangles = tables.triangles.data();
    k.edges_double = tables.edges_double.data();
    k.triangles_double = tables.triangles_double.data();
    k.triangle_accuracy_target = triangle_accuracy_target;
    k.point_accuracy_target = point_accuracy_target;
}

}  // namespace treecage::detail
