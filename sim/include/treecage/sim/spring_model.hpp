#pragma once
// The shared, immutable part of the spring simulation (the Jolt split: settings and topology
// here, positions and velocities in SpringSimulation): for every cage vertex its mass, its
// springs and its drag area, derived once from the branches inside each cage.
//
// The model in one paragraph (docs/simulation.md has the derivation): the particles are the cage
// vertices and the state is the binding's controls d, each vertex's displacement from its
// *carried* rest position (the rest position moved along by the parent cage). Springs act on d,
// which is the deformation of the branch relative to its parent: a swaying limb carries its
// twigs' rest shapes along, and the twigs, having mass, lag and overshoot it (their equation of
// motion holds the carried acceleration as an inertial force). Each cage is a cantilever: the
// ring of vertices at the branch's base is clamped to its carried rest (d = 0), the rings above
// it spring back with a stiffness from Rayleigh–Ritz on the tapered branch (k = 3EI/L³ for a
// uniform one; thick and short is stiff, thin and long is whippy, f ∝ r/L²) and a modal mass
// from the branch and its whole subtree (wood and leaves, a child weighted by where it sits).
// Rings near the base are stiffer than the tip ring (by the cantilever's deflection shape).
// Springs along the cage edges keep a cage from collapsing; the wood damps with a ratio ζ; the
// air drags each cage by F = ½ρC_d·A·|v_rel|·v_rel with v_rel the air velocity minus the vertex
// velocity (bark area 2rL per branch segment, blade area of the leaves), and every cage's
// subtree load is passed on to its parent.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// Material, drag and integration parameters. The defaults are green hardwood with fresh leaves.
struct SpringSettings {
    // Wood and leaves.
    float elastic_modulus = 1.0e10f;  ///< Young's modulus E of green wood [Pa]
    float wood_density = 800.0f;      ///< density of green wood [kg/m³]
    float leaf_mass_per_area = 0.2f;  ///< fresh leaf mass per blade area [kg/m²]
    /// Multiplies every branch's bending stiffness [1]. Clamped Euler–Bernoulli cantilevers
    /// overestimate measured tree frequencies 2–3× (the root plate rotates, junctions give,
    /// young wood is softer); 0.2 puts a 14 m birch's trunk at 0.6 Hz and its limbs at 2–3 Hz.
    float stiffness_scale = 0.2f;
    /// Soft ceiling on a cage's natural frequency: f → f / (1 + (f/f_max)⁴)^¼, reached by giving
    /// the cage more inertia (its stiffness, hence its deflection under load, stays physical).
    /// Stubby twigs are physically 100+ Hz; the ceiling keeps their motion visible as sway
    /// rather than buzz and bounds the substep rate. [Hz]
    float max_frequency = 5.0f;
    float damping_ratio = 0.05f;  ///< ζ of the wood's own damping, on d [1], in [0, 0.9]
    /// Stiffness along a cage's branch axis over the stiffness across it: branches bend far more
    /// easily than they stretch [1], ≥ 1.
    float axial_stiffness_ratio = 4.0f;
    /// Stiffness of the springs along the cage edges over a vertex's bending stiffness [1].
    float structural_stiffness_ratio = 0.5f;
    /// Rings between the base and the tip (cages of several segments) are stiffer than the tip
    /// ring by 1/ψ(s), ψ the cantilever's deflection shape; this caps that factor [1], ≥ 1.
    float base_stiffness_ratio = 16.0f;

    // Drag.
    float bark_drag_coefficient = 1.0f;  ///< C_d of a branch (cylinder in cross-flow) [1]
    float leaf_drag_coefficient = 0.4f;  ///< C_d per blade area, leaves at random angles [1]
    /// Above this relative speed leaves fold and streamline (reconfiguration): their drag grows
    /// as |v|^(2 − vogel) instead of |v|². [m/s]
    float leaf_reconfiguration_speed = 4.0f;
    float leaf_vogel_exponent = 0.6f;  ///< [0, 1]

    // Gravity (used by growth: the rest pose is the full-grown tree's equilibrium).
    float gravity = 9.81f;  ///< [m/s²]

    // Integration.
    /// Largest internal time step [s]; the step is also bounded by the stiffest spring.
    float max_substep = 1.0f / 60.0f;
    /// Each cage samples the wind at most this far apart in time and interpolates linearly in
    /// between (the finest turbulence changes over ~0.2 s; sampling is most of a step's cost)
    /// [s]. Rounded down to a whole number of steps, at least one.
    float wind_sample_interval = 0.025f;

    /// Checks every field; the message names it, e.g. "springs.elastic_modulus".
    Status validate(const std::string& where = "springs") const;
};

/// What the model derived for one cage (for diagnostics, tests and the docs).
struct SpringCage {
    std::uint32_t branch = 0;        ///< the branch the cage is built around
    std::int32_t parent = -1;        ///< carrying cage, -1 for a root
    int level = 0;                   ///< 0 for a root
    std::uint32_t first_vertex = 0;  ///< in the control layout
    std::uint32_t vertex_count = 0;  ///< 4·(segments + 1); the first 4 (the base ring) are clamped
    float bending_stiffness = 0.0f;  ///< generalised stiffness at the tip, before the ceiling [N/m]
    float modal_mass = 0.0f;         ///< generalised mass at the tip [kg]
    /// The generalised mass the simulation uses: modal_mass, or more when the frequency ceiling
    /// slows the cage (bending_stiffness / (2π·natural_frequency)²) [kg].
    float inertia = 0.0f;
    float physical_frequency = 0.0f;  ///< sqrt(k/m)/2π before the ceiling [Hz]
    float natural_frequency = 0.0f;   ///< after the ceiling: what the simulation uses [Hz]
    float subtree_mass = 0.0f;        ///< wood and leaves of the branch and all below it [kg]
    float bark_area = 0.0f;           ///< projected bark area (2rL) of the branches it moves [m²]
    float leaf_area = 0.0f;           ///< blade area of the leaves it moves [m²]
    float attach_shape = 0.0f;        ///< ψ_parent at its attachment: the share its parent feels
    float length = 0.0f;              ///< chord length of its branch, base to tip [m]
    glm::vec3 wind_point{0.0f};       ///< rest centroid of its vertices, where it samples the wind
    glm::vec3 rest_axis{0.0f, 1.0f, 0.0f};  ///< unit branch axis at rest (box axes[2])
};

/// One spring along a cage edge.
struct StructuralSpring {
    std::uint32_t a = 0, b = 0;  ///< control indices
    float rest_length = 0.0f;    ///< [m]
    float stiffness = 0.0f;      ///< [N/m]
};

/// The immutable spring system of a rigged tree. Move-only value; share it between simulations.
class SpringModel {
public:
    /// Derives masses, springs and drag areas from the tree, its rig and the rig's binding
    /// (whose carrying weights it copies). The rig's cages must be box cages (4 vertices per
    /// ring). Errors name the setting or the branch: bad settings, a binding that is not the
    /// rig's, a branch without mass (zero radius).
    static Result<SpringModel> build(const TreeModel& model, const CageRig& rig,
                                     const Binding& binding, const SpringSettings& settings);

    const SpringSettings& settings() const { return settings_; }
    /// #K, all cage vertices (the controls are #K×3 floats).
    std::size_t vertex_count() const { return mass_.size(); }
    std::size_t cage_count() const { return cages_.size(); }
    /// The internal time step [s]: min(max_substep, 1/ω_max), ω_max a Gershgorin bound of the
    /// stiffest vertex's springs.
    double substep() const { return substep_; }
    /// ω_max, the bound on the highest angular frequency of the linearised system [rad/s].
    double max_angular_frequency() const { return max_angular_frequency_; }
    /// Steps between two wind samples of a cage (≥ 1).
    std::uint32_t wind_sample_steps() const { return wind_sample_steps_; }

    std::span<const SpringCage> cages() const { return cages_; }
    std::span<const StructuralSpring> structural_springs() const { return edges_; }
    /// Per cage vertex: its inertia [kg] (its share of the cage's inertia), 0 when clamped.
    std::span<const float> vertex_masses() const { return mass_; }
    /// Per cage vertex: its share of the cage's modal mass [kg], what gravity pulls on.
    std::span<const float> vertex_weights() const { return weight_; }
    /// Per cage vertex: its bending (across the axis) stiffness [N/m], 0 when clamped.
    std::span<const float> vertex_stiffness() const { return stiffness_; }
    /// M_c of cage c (#C_c × #C_parent, row-major), copied from the binding; empty for a root.
    std::span<const float> carry_weights(std::size_t cage) const;

    /// A number that changes when anything the state depends on changes (saved states carry
    /// it so that a state cannot be restored into a different model).
    std::uint64_t fingerprint() const { return fingerprint_; }

private:
    friend class SpringSimulation;
    SpringModel() = default;

    SpringSettings settings_;
    double substep_ = 0.0;
    double max_angular_frequency_ = 0.0;
    std::uint32_t wind_sample_steps_ = 1;
    std::uint64_t fingerprint_ = 0;

    std::vector<SpringCage> cages_;
    std::vector<std::uint32_t> level_offsets_;  // cages of level l: level_cages_[offsets[l]..)
    std::vector<std::uint32_t> level_cages_;
    // Subtree loads: for cage a, the pairs (child c of a, cage g in c's subtree, c included)
    // whose wind load a carries, taken as if c's subtree were rigidly attached to a.
    struct PassedLoad {
        std::uint32_t child;
        std::uint32_t member;
    };
    std::vector<std::uint32_t> passed_offsets_;  // per cage + 1, into passed_
    std::vector<PassedLoad> passed_;
    std::vector<std::uint32_t> mean_carry_offsets_;  // per cage + 1, into mean_carry_
    std::vector<float> mean_carry_;  // per child cage: its carry rows averaged (#C_parent)
    std::vector<std::uint32_t> carry_offsets_;  // per cage + 1, into carry_
    std::vector<float> carry_;
    std::vector<float> carry_columns_;  // the same, transposed (#C_parent × #C_c), for the loops
    std::vector<std::uint32_t> edge_offsets_;  // per cage + 1, into edges_
    std::vector<StructuralSpring> edges_;
    std::vector<float> rest_;  // #K×3

    // Per cage vertex (#K). Clamped vertices have zero mass and coefficients.
    std::vector<float> mass_;    // inertia
    std::vector<float> weight_;  // modal mass, for gravity
    std::vector<float> stiffness_;
    std::vector<float> load_share_;      // share of the cage's generalised load (w_r / 4)
    std::vector<float> bark_drag_area_;  // C_d·A of the bark it carries [m²]
    std::vector<float> leaf_drag_area_;  // C_d·A of the leaves it carries [m²]
    // Discrete coefficients of the own spring, across and along the axis, matched so that the
    // scheme's free oscillation has exactly the continuous frequency and decay (see .cpp).
    std::vector<float> lateral_k_, lateral_g_, axial_k_, axial_g_;
    // Per cage: C_d·A of everything it moves (not weighted by the deflection shape), for the
    // load it passes to its ancestors.
    std::vector<float> bark_drag_total_, leaf_drag_total_;
};

}  // namespace treecage
