#pragma once
// Private to the generator: deterministic math, the PRNG, and the tree's structure (branches,
// skeleton samples, leaves) between the structure stage and the mesh stage.
//
// Everything here is IEEE double arithmetic (+ − × ÷ √, which are correctly rounded) and
// conversions that are exact or round-to-nearest; no libm transcendental, no std::
// distribution. With -ffp-contract=off (TreecageCompileOptions) that gives the same bits on
// every machine.

#include <cstdint>
#include <string>
#include <vector>

#include "treecage/engine/generator.hpp"

namespace treecage::generator_detail {

// ---------------------------------------------------------------------------------------------
// Vectors in double: the structure is computed in double and rounded to float once, at output.

struct Vec3 {
    double x = 0.0, y = 0.0, z = 0.0;
};
inline Vec3 operator+(Vec3 a, Vec3 b) {
    return {a.x + b.x, a.y + b.y, a.z + b.z};
}
inline Vec3 operator-(Vec3 a, Vec3 b) {
    return {a.x - b.x, a.y - b.y, a.z - b.z};
}
inline Vec3 operator-(Vec3 a) {
    return {-a.x, -a.y, -a.z};
}
inline Vec3 operator*(double s, Vec3 a) {
    return {s * a.x, s * a.y, s * a.z};
}
inline double dot(Vec3 a, Vec3 b) {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}
inline Vec3 cross(Vec3 a, Vec3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
double length(Vec3 a);
/// a / |a|, or `fallback` when |a| is (nearly) zero.
Vec3 normalize_or(Vec3 a, Vec3 fallback);
/// The part of `a` perpendicular to the unit vector `n`.
inline Vec3 perpendicular_part(Vec3 a, Vec3 n) {
    return a - dot(a, n) * n;
}
inline Vec3 lerp(Vec3 a, Vec3 b, double t) {
    return a + t * (b - a);
}

// ---------------------------------------------------------------------------------------------
// Deterministic transcendental functions (relative error ~1e-16 on the ranges used here).

double det_sin(double x);
double det_cos(double x);
double det_log(double x);  ///< x > 0
double det_exp(double x);
double det_pow(double base, double exponent);  ///< base > 0
constexpr double pi = 3.14159265358979323846;
constexpr double degrees = pi / 180.0;

// ---------------------------------------------------------------------------------------------
// PRNG: splitmix64. One independent stream per branch (and one per twig for its leaves), seeded
// by hashing, so that no stage's random draws depend on another stage or on the tessellation.

std::uint64_t mix64(std::uint64_t a, std::uint64_t b);

class Rng {
public:
    explicit Rng(std::uint64_t seed) : state_(seed) {}
    std::uint64_t next();
    /// Uniform in [0,1): the top 53 bits scaled by 2^-53 (exact).
    double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
    /// Uniform in [-1,1).
    double symmetric() { return 2.0 * uniform() - 1.0; }

private:
    std::uint64_t state_;
};

// ---------------------------------------------------------------------------------------------
// The structure: what generate_tree() decides before any vertex exists.

/// A branching point on a branch: its children attach at arc length `s`; over the window
/// [s, s + window] the branch's cross-section drops by exactly the children's share.
struct Node {
    double s = 0.0;
    double window = 0.0;
    std::vector<std::uint32_t> children;  ///< branch ids
    double children_load = 0.0;           ///< Σ load of the children
    int sample = -1;                      ///< index of its point in the branch's samples
};

/// One point of a branch's skeleton, with the frame the mesh and the children need.
struct Sample {
    double s = 0.0;     ///< arc length from the branch's base [m]
    Vec3 position;      ///< on the branch's axis [m]
    double radius = 0;  ///< [m]
    Vec3 tangent;       ///< unit, mean of the adjacent segment directions
    Vec3 normal;        ///< unit, ⟂ tangent, parallel-transported from the base
    int node = -1;      ///< index into Branch::nodes when the children attach here
};

/// A leaf card: where its stalk leaves the twig, and the blade's frame.
struct Leaf {
    Vec3 stalk_base;  ///< on the twig's surface
    Vec3 blade_base;  ///< end of the stalk
    Vec3 along;       ///< unit, base → tip of the blade
    Vec3 up;          ///< unit, the blade's upper side (its front face)
};

struct BranchPlan {
    int order = 1;
    std::int32_t parent = -1;
    int parent_node = -1;  ///< index into the parent's nodes
    std::uint64_t seed = 0;
    double length = 0.0;   ///< [m]
    double angle = 0.0;    ///< to the parent's axis [rad]
    double azimuth = 0.0;  ///< around the parent, in the parent's frame [rad]
    int segments = 1;      ///< skeleton segments (between branchings), from its level
    double tropism_base = 0.0, tropism_tip = 0.0, wander = 0.0;  ///< [1/m]
    std::vector<Node> nodes;                                     ///< ascending s
    double load = 0.0;            ///< shoot carried at the base [m of shoot]
    std::vector<Sample> samples;  ///< the skeleton, base to tip
    std::vector<Leaf> leaves;     ///< empty unless a twig and leaves were asked for
    bool twig = false;            ///< has no sub-branches: carries the leaves
};

/// A branch's skeleton interpolated at arc length s (clamped to the skeleton): position, radius,
/// tangent and normal. `hint` is the segment to start searching from, and is left at the
/// segment found, so that calls with ascending s cost O(1) each.
Sample sample_at(const std::vector<Sample>& samples, double s, std::size_t& hint);

struct Structure {
    std::vector<BranchPlan> branches;  ///< depth-first: parents before children
    double pipe_exponent = 2.5;
};

/// Plans the branches, their skeletons and radii, and (if `leaves`) the leaf cards.
/// Parameters must already be valid. An Error only when the tree would be too large.
Result<Structure> grow_structure(const TreeParameters& parameters, std::uint32_t seed, bool leaves);

/// Mesh sizes for a detail value, computed before allocating anything.
struct MeshCounts {
    std::size_t vertices = 0;
    std::size_t indices = 0;
};
MeshCounts count_mesh(const Structure& structure, float detail);

/// Builds the mesh and the model's branch list from the structure (the leaf size comes from
/// `parameters`).
TreeModel build_model(const Structure& structure, const TreeParameters& parameters, float detail);

}  // namespace treecage::generator_detail
