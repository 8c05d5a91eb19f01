#pragma once
// The seeded procedural tree generator: presets ("apple", "birch") and generate_tree().
//
// A tree is grown in two stages. The *structure* (branch count, skeletons, radii, leaf
// placement) depends only on TreeParameters and GenerateOptions::seed. The *mesh* (tube rings
// around each skeleton, leaf cards) adds GenerateOptions::detail, which changes only the
// tessellation: every detail value gives the same branches, bit for bit.
//
// Determinism: the same parameters and seed give a bit-identical TreeModel on every machine
// and build (own PRNG, own float conversions and transcendental functions, IEEE double/float
// arithmetic only, no FMA contraction, single-threaded). See docs/generator.md.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// How the branches of one order sit on their parents and grow. TreeParameters::levels[0]
/// describes order 2 (limbs on the trunk), levels[1] order 3, and so on.
/// Angles are in degrees, lengths in metres, arc-length fractions in [0,1] of the parent.
struct BranchLevel {
    // Where the children sit on their parent.
    float nodes_per_metre = 2.0f;   ///< branching nodes per metre of the parent's span [1/m]
    int whorl = 1;                  ///< children per node, spread evenly around the parent [1]
    float span_start = 0.2f;        ///< first node's arc-length fraction on the parent [0,1)
    float span_end = 0.95f;         ///< last node's arc-length fraction on the parent (start,1]
    float divergence_deg = 137.5f;  ///< azimuth step from one node to the next (phyllotaxis) [deg]
    float azimuth_jitter_deg = 15.0f;  ///< ± random azimuth offset per child [deg]
    float position_jitter = 0.6f;      ///< random shift of a node inside its slot of the span [0,1]

    // The child itself.
    float length_ratio = 0.5f;  ///< child length / parent length, for a child at span_start [1]
    float length_taper = 0.5f;  ///< how much shorter children are at span_end: 0 none, 1 zero [0,1]
    float length_jitter = 0.2f;     ///< ± relative random change of each child's length [0,1)
    float angle_start_deg = 60.0f;  ///< angle between child and parent axis at span_start [deg]
    float angle_end_deg = 40.0f;    ///< the same at span_end (interpolated in between) [deg]
    float angle_jitter_deg = 8.0f;  ///< ± random change of the branching angle [deg]

    // How it bends as it grows (per metre of its own length).
    float tropism_base = 0.0f;  ///< steering toward +Y at the base; < 0 bends down [1/m]
    float tropism_tip = 0.0f;   ///< the same at the tip (interpolated along the branch) [1/m]
    float wander = 0.3f;        ///< random steering (crookedness) [1/m]
    /// Resolution along the branch [1]: mesh rings = 1 + detail·segments, and skeleton points
    /// at most length/segments apart (closer where the branch bends; see docs/generator.md).
    int segments = 8;
};

/// Everything that shapes a tree. Presets fill it; generate_tree() checks it and says which
/// field is wrong. Units: metres, degrees, per-metre rates; fractions are dimensionless.
struct TreeParameters {
    // Trunk (order 1).
    float trunk_height = 4.0f;        ///< trunk arc length, ground to apex [m]
    float trunk_radius = 0.15f;       ///< trunk radius at the ground, before the flare [m]
    float trunk_flare = 0.3f;         ///< extra radius at the ground: r·(1+flare) [1]
    float trunk_flare_height = 0.4f;  ///< height over which the flare fades out [m]
    float trunk_lean_deg = 3.0f;      ///< tilt of the trunk's base from vertical, random azimuth
    float trunk_wander = 0.1f;        ///< random steering of the trunk [1/m]
    float trunk_tropism = 0.2f;       ///< steering back toward +Y [1/m]
    int trunk_segments = 24;          ///< as BranchLevel::segments, for the trunk [1]

    // Radii: the pipe model r_parent^n = Σ r_child^n, cross-section ∝ the shoots it carries.
    float pipe_exponent = 2.5f;  ///< n, in [1.5, 3.5] (da Vinci's rule is 2) [1]
    float bud_load = 0.05f;      ///< what a branch tip carries, in metres of shoot; sets how
                                 ///< thin the tips are relative to the trunk [m]

    /// Orders 2, 3, ... (at most 4 levels, so at most 5 orders). Empty: a bare trunk.
    std::vector<BranchLevel> levels;

    // Leaves: cards on the twigs, the branches that have no sub-branches.
    float leaves_per_metre = 20.0f;  ///< leaves per metre of twig span [1/m]
    float leaf_span_start = 0.3f;    ///< leaves from this arc-length fraction of a twig on [0,1)
    float leaf_length = 0.07f;       ///< blade length [m]
    float leaf_width = 0.04f;        ///< blade width [m]
    float petiole_length = 0.015f;   ///< stalk from the twig's surface to the blade [m]
    float leaf_angle_deg = 50.0f;    ///< angle between the twig's axis and the stalk [deg]
    float leaf_droop = 0.4f;         ///< how far the blade hangs: 0 follows the stalk, 1 down [0,1]
    float leaf_divergence_deg = 137.5f;  ///< azimuth step between successive leaves [deg]
};

/// Names of the built-in presets, in a stable order: "apple", "birch".
std::vector<std::string> preset_names();

/// The parameters of a preset; an unknown name gives an Error listing the valid names.
Result<TreeParameters> preset_parameters(std::string_view name);

/// The preset used when the user names none: "apple".
std::string_view default_preset_name();

/// How to build one tree from parameters.
struct GenerateOptions {
    std::uint32_t seed = 1;  ///< same seed, same tree (bit for bit)
    /// Tessellation only: ring sides, rings per metre and leaf subdivision scale with it; the
    /// branch structure does not change. 1 ≈ a real-time tree; see docs/generator.md for the
    /// vertex counts. Must be in (0, 64].
    float detail = 1.0f;
    bool leaves = true;  ///< false: bark only (the branch structure is the same)
};

/// Grows a tree. The result passes validate(): branch 0 is the trunk, parents come before
/// children (depth-first, so a limb's sub-branches follow it contiguously), every vertex has
/// a branch id and a material, normals are unit length, triangles are counter-clockwise seen
/// from outside. Each child's first skeleton point lies on its parent's surface at
/// attach_parameter. Bad parameters or options (NaN, out of range, a tree too large to
/// build) give an Error that names the field, e.g. "levels[1].angle_start_deg".
Result<TreeModel> generate_tree(const TreeParameters& parameters, const GenerateOptions& options);

}  // namespace treecage
