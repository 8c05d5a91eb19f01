#pragma once
// Per-cage data shared by the scalar and vectorised mean value coordinate kernels, computed once
// per call: vertices relative to the cage's centre, the undirected edges, and per triangle its
// three edges (the edge opposite each corner, with the sign that turns the stored edge into the
// triangle's own direction) and its normal.

#include <cstdint>
#include <span>
#include <vector>

namespace treecage::detail {

struct MvcCage {
    double centre[3] = {0, 0, 0};  ///< bounding-box centre; every position is taken relative to it
    double size = 0;               ///< bounding-box diagonal: all tolerances are relative to it
    std::uint32_t vertex_count = 0;
    std::uint32_t edge_count = 0;
    std::uint32_t triangle_count = 0;
    std::vector<double> vertices;  ///< #C×3, relative to centre
    /// #E×2: edge e joins edge_vertices[2e] -> edge_vertices[2e+1] (the direction in which the
    /// first triangle that uses it walks it).
    std::vector<std::uint32_t> edge_vertices;
    /// #E×10 per edge j→k: P = pⱼ×pₖ, E = pₖ−pⱼ, S = pⱼ+pₖ, pⱼ·pₖ. For aᵢ = pᵢ − x,
    /// aⱼ×aₖ = P − x×E and aⱼ·aₖ = pⱼ·pₖ − x·S + x·x lose nothing to cancellation when x is far.
    std::vector<double> edge_terms;
    std::vector<std::uint32_t> triangle_vertices;  ///< #T×3
    /// #T×3: triangle_edges[3t+i] is the edge opposite corner i, i.e. from corner i+1 to i+2.
    std::vector<std::uint32_t> triangle_edges;
    /// #T×3: +1 when the triangle walks its edge i in the stored direction, −1 otherwise.
    std::vector<double> triangle_edge_signs;
    std::vector<double> triangle_normals;  ///< #T×3, (p1−p0)×(p2−p0): length = twice the area
};

/// Builds the per-cage data. cage_triangles must index cage_vertices (validate_cage).
MvcCage build_mvc_cage(std::span<const double> cage_vertices,
                       std::span<const std::uint32_t> cage_triangles);

/// Tolerance, relative to the cage size, below which a point counts as on a vertex, an edge or
/// a face (plane). For float input it covers the rounding of coordinates that were meant to lie
/// exactly on the boundary (e.g. an edge midpoint computed in float).
inline constexpr double boundary_tolerance_float = 1e-6;
inline constexpr double boundary_tolerance_double = 1e-11;

/// Mean value coordinates of one point by the careful scalar formula in double, with exact
/// boundary cases. x: position relative to cage.centre. tolerance: absolute (already multiplied
/// by cage.size). weights: #C, written (not accumulated). scratch: at least
/// 3·#C + 6·#E + #T doubles.
void mvc_point_exact(const MvcCage& cage, const double x[3], double tolerance, double* weights,
                     double* scratch);

}  // namespace treecage::detail
