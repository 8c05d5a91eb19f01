#pragma once
// Growth from a seedling to the full tree, applied through the cages.
//
// The schedule: every branch is born when its parent has grown past the bud it sits on (its
// attach_parameter) plus a bud delay, then its length follows a logistic curve over a period
// that shrinks with its relative length; the trunk starts as a stub. Radii follow the pipe model
// at every time: r_b(t)^n = r_own,b(t)^n + Σ_children r_c(t)^n, where a branch's own share
// r_own grows with its length, so the rule holds by construction and thickening follows the
// crown. Unborn branches have length and radius zero: they collapse onto their attachment.
//
// The geometry: a growing branch is its cage scaled about its base, by λ (its length fraction)
// along its axis and σ (its radius fraction) across. Mean value coordinates reproduce affine
// maps, so scaling every cage of a vertex's cage chain by one affine map S moves the blended
// vertex by exactly S, for every blend weight w. Growth is therefore one affine map per cage
// applied after the deformation, x = A_cage(v)(deformed(v)), with
//     A_c(x) = A_parent(b_c) + S_c·(x − b_c)
// (b_c the deformed base of the branch, S_c its own scaling): a child rides on its grown parent
// at its attachment and is shaped only by its own scaling. Normals follow by the cofactor of
// S_c. It needs a rig where every branch with vertices has its own cage (depth = the tree's
// highest order) and uses only the public deform API.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/cage_rig.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// The growth schedule's parameters. Times are clip seconds.
struct GrowthSettings {
    float growth_seconds = 10.0f;     ///< from the seedling (t = 0) to the full tree [s]
    float seedling_fraction = 0.05f;  ///< the trunk's length at t = 0 over its full length [0, 1)
    /// Steepness k of every logistic curve over its own period (normalised to start at exactly
    /// 0 and end at exactly 1): small is nearly linear, large is a sudden spurt [1], (0, 50].
    float steepness = 6.0f;
    /// Between the parent's growth passing a bud and the branch starting to grow, as a fraction
    /// of the trunk's growth period [1], [0, 1].
    float bud_delay = 0.03f;
    /// A branch grows over (L_branch / L_trunk)^e of the trunk's period: twigs are quick [1].
    float duration_exponent = 0.5f;
    float pipe_exponent = 2.5f;  ///< n of the pipe model, in [1, 4] (da Vinci's rule is 2)
    /// Floor of a branch's own (tip) share of its full base radius, for trees whose radii do
    /// not follow the pipe model exactly [0, 1].
    float min_own_radius = 0.25f;
    /// Gravity sag of growing branches: a long young shoot is thin and sags, then stiffens as it
    /// thickens (the springs give it secondary motion). Off leaves the springs at rest.
    bool sag = true;
    /// Cap on how many times the full-grown sag angle a growing branch may sag [1], [1, 100].
    float max_sag_ratio = 3.0f;

    /// Checks every field; the message names it (e.g. "growth.steepness").
    Status validate(const std::string& where = "growth") const;
};

/// Per cage, 12 floats: a 3×4 affine map, row-major, x' = A·(x, 1).
inline constexpr std::size_t growth_transform_floats = 12;
/// Per cage, 9 floats: a 3×3 matrix, row-major, proportional to the cofactor of A's linear part
/// (n' ∝ C·n for normals; zero for a collapsed branch).
inline constexpr std::size_t growth_normal_floats = 9;

/// The immutable schedule of one rigged tree.
class GrowthSchedule {
public:
    static constexpr std::uint32_t no_cage = 0xffffffffu;

    /// Builds the schedule. Errors: bad settings, a rig in which some branch with vertices has
    /// no cage of its own (the message says the depth needed), a rig of another tree.
    static Result<GrowthSchedule> build(const TreeModel& model, const CageRig& rig,
                                        const GrowthSettings& settings);

    const GrowthSettings& settings() const { return settings_; }
    std::size_t branch_count() const { return births_.size(); }
    std::size_t cage_count() const { return cage_branch_.size(); }
    /// Time at which everything is full grown [s] (= settings().growth_seconds).
    double end_time() const { return settings_.growth_seconds; }
    /// When a branch starts to grow [s] (the trunk: 0).
    double birth_time(std::size_t branch) const { return births_[branch]; }
    /// How long its length grows [s].
    double growth_period(std::size_t branch) const { return periods_[branch]; }
    /// The branch's attachment parameter on its parent (0 for the trunk).
    float attach_parameter(std::size_t branch) const { return attach_[branch]; }

    /// λ: a branch's length at time t over its full length, in [0, 1]; 1 from end_time() on.
    float length_fraction(std::size_t branch, double time) const;
    /// Every branch's λ and σ (radius fraction) at time t, and the modelled pipe radius
    /// r_b(t) [m]. Each span has branch_count() entries (radii may be empty). σ = r_b(t)/r_b(end).
    /// Allocates nothing.
    void evaluate(double time, std::span<float> length_fractions, std::span<float> radius_fractions,
                  std::span<float> radii) const;

    /// The growth maps of every cage for one frame. `length_fractions`, `radius_fractions`:
    /// from evaluate(); `cage_positions`: the frame's deformed cage vertices (#K×3, e.g. from
    /// cage_positions_from_controls). Writes cage_count() × growth_transform_floats and
    /// cage_count() × growth_normal_floats floats. Allocates nothing.
    void cage_transforms(std::span<const float> length_fractions,
                         std::span<const float> radius_fractions,
                         std::span<const float> cage_positions, std::span<float> transforms,
                         std::span<float> normal_transforms) const;

    /// Per cage, the sim's loads for growth: drag scale λσ (area ∝ r·L) and the extra gravity
    /// across the branch, in weights, that makes it sag by min(λ³/σ², max_sag_ratio) times its
    /// full-grown sag angle (0 without sag). Spans of cage_count(). Allocates nothing.
    void cage_loads(std::span<const float> length_fractions,
                    std::span<const float> radius_fractions, std::span<float> drag_scale,
                    std::span<float> gravity_factor) const;

    /// Per mesh vertex, the cage whose map moves it (its branch's own cage), or no_cage.
    std::span<const std::uint32_t> vertex_cages() const { return vertex_cages_; }

private:
    GrowthSchedule() = default;

    GrowthSettings settings_;
    std::vector<double> births_, periods_;
    std::vector<float> attach_;
    std::vector<std::int32_t> parents_;
    std::vector<float> own_radius_;   // full own share of each branch's base radius [m]
    std::vector<float> full_radius_;  // r_b at the end by the same formula [m]
    float trunk_seedling_ = 0.0f;

    // Per cage.
    std::vector<std::uint32_t> cage_branch_;
    std::vector<std::int32_t> cage_parent_;
    std::vector<std::uint32_t> cage_first_vertex_;
    std::vector<std::uint32_t> cage_vertex_count_;
    std::vector<int> cage_segments_;
    std::vector<glm::vec3> cage_rest_base_;  // the branch's base (the box origin)
    std::vector<glm::vec3> cage_rest_axis_;
    // The base in the box's own trilinear coordinates: segment and (u, v, t) in it.
    std::vector<int> cage_base_segment_;
    std::vector<glm::vec3> cage_base_weights_;
    std::vector<float> rest_vertices_;  // #K×3, to turn positions into displacements

    std::vector<std::uint32_t> vertex_cages_;
};

/// Applies the growth maps to deformed vertices: a job (spans in, spans out, no allocation).
/// positions_out[v] = A_c·(positions_in[v], 1) and normals_out[v] = normalize(C_c·normals_in[v])
/// with c = vertex_cages[v]; a vertex with no cage, or a collapsed normal, is copied. Outputs may
/// be the inputs themselves (in place), not partly overlapping them.
struct GrowthJob {
    std::span<const float> positions_in;            ///< #V×3
    std::span<const float> normals_in;              ///< #V×3, or empty to skip normals
    std::span<const std::uint32_t> vertex_cages;    ///< #V (GrowthSchedule::vertex_cages())
    std::span<const float> cage_transforms;         ///< #cages × 12
    std::span<const float> cage_normal_transforms;  ///< #cages × 9 (may be empty without normals)
    std::span<float> positions_out;                 ///< #V×3
    std::span<float> normals_out;                   ///< #V×3, or empty
    int threads = 0;                                ///< OpenMP threads; 0 = all available

    /// Checks sizes, aliasing and cage indices; the message names the field.
    Status Validate() const;
    /// Validate(), then apply. Bit-identical for any thread count. Allocates nothing.
    Status Run() const;
};

}  // namespace treecage
