#pragma once
// Mean value coordinates (Ju, Schaefer, Warren 2005) of points with respect to a closed,
// consistently oriented triangle cage: the weights that carry a mesh with its cage.
//
// Exact at the boundary: a point at a cage vertex gets that vertex alone, a point on an edge the
// linear interpolation of its two ends, a point on a face its barycentric coordinates; a face
// whose plane contains the point (the point being outside the face, e.g. on the plane's
// extension or on an edge's extended line) contributes nothing. "On" means within a tolerance
// relative to the cage's size (its bounding-box diagonal), so scaling the scene changes nothing.
//
// Accuracy (measured; see docs/mean-value-coordinates.md): the double overload computes every
// point by the careful scalar formula in double (linear precision ~1e-11 × cage diagonal). The
// float overload runs a vectorised float kernel; triangles seen nearly edge-on from a point, and
// points near the boundary or far away, are computed in double. Float weights agree with the
// double ones to within 1e-5 of the point's largest weight in and around box-like cages (median
// ~1e-6, inside ~1e-7), 3e-5 around a 192-triangle sphere; they reproduce the point to
// |Σ wᵢcᵢ − x| ≤ 1e-5 × cage diagonal (typically ~1e-7). Results do not depend on the thread
// count (bit-identical); AVX2+FMA (chosen at run time when the CPU has it) and the portable SSE2
// kernel differ in the last bits.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "treecage/model/result.hpp"

namespace treecage {

/// Checks that a cage is usable for mean_value_coordinates: at least 4 vertices and 4 triangles,
/// finite coordinates, indices in range, no degenerate (zero-area or repeated-index) triangle,
/// closed and 2-manifold (every edge shared by exactly two triangles, used once in each
/// direction, so orientation is consistent), outward orientation (counter-clockwise seen from
/// outside: positive enclosed volume). On failure the message starts with `where` and says what
/// is wrong and at which triangle, edge or vertex.
/// cage_vertices: #C×3 positions; cage_triangles: #T×3 vertex indices.
Status validate_cage(std::span<const float> cage_vertices,
                     std::span<const std::uint32_t> cage_triangles, const std::string& where);
/// Same checks on a double-precision cage.
Status validate_cage(std::span<const double> cage_vertices,
                     std::span<const std::uint32_t> cage_triangles, const std::string& where);

/// Mean value coordinates of each point with respect to the cage, for points inside, on and
/// outside the cage (exterior weights may be negative). Each row sums to 1 and reproduces its
/// point: Σ_c weights[p·#C + c] · cage_vertices[c] = points[p].
/// points: #P×3; cage_vertices: #C×3; cage_triangles: #T×3; weights: #P×#C row-major, allocated
/// by the caller (weights.size() == #P·#C). threads: 0 = all available. Allocates only small
/// per-thread scratch (O(#C + #T)). Precondition (asserted cheaply, not re-validated):
/// validate_cage passed on this cage.
void mean_value_coordinates(std::span<const float> points, std::span<const float> cage_vertices,
                            std::span<const std::uint32_t> cage_triangles, std::span<float> weights,
                            int threads = 0);
/// Which float kernel mean_value_coordinates_with_stats runs: the best this CPU supports (AVX2+FMA,
/// 8 lanes, when present), or the portable one (SSE2, 4 lanes) that every x86-64 runs.
enum class MvcInstructionSet { best, portable };

/// What a float mean value coordinate run did, for benchmarks and tests.
struct MvcStats {
    const char* instruction_set = "";   ///< "avx2+fma", "sse2" or "portable"
    int lanes = 1;                      ///< points per SIMD call
    std::size_t points_recomputed = 0;  ///< points the float kernel handed to the double path
    /// (point, triangle) pairs the float kernel computed in double (nearly edge-on triangles)
    std::uint64_t triangles_in_double = 0;
};

/// mean_value_coordinates for float, with the choice of kernel and a report of what ran.
MvcStats mean_value_coordinates_with_stats(
    std::span<const float> points, std::span<const float> cage_vertices,
    std::span<const std::uint32_t> cage_triangles, std::span<float> weights, int threads = 0,
    MvcInstructionSet instruction_set = MvcInstructionSet::best);

/// Double-precision version: every point by the careful scalar formula in double.
void mean_value_coordinates(std::span<const double> points, std::span<const double> cage_vertices,
                            std::span<const std::uint32_t> cage_triangles,
                            std::span<double> weights, int threads = 0);

}  // namespace treecage
