// How far the presets move, against beam theory and against what real trees do.
//
// 1. Every cage of the apple's full rig, loaded by a force P at its tip ring, settles at the
//    deflection P/k of its own spring, and k is no softer than the tapered Euler–Bernoulli
//    cantilever (unit-load method, δ/P = ∫₀ᴸ (L − x)²/(E·I(x)) dx, I = πr⁴/4, computed here from
//    the skeleton, independently of the model's Rayleigh–Ritz integral). Nothing else — not the
//    frequency ceiling, the structural springs, the carried rest or the clamped base ring —
//    limits a static deflection.
// 2. A 3.6 m apple tree of real proportions (a 12 cm trunk, twigs 5–11 mm thick) moves in a
//    Beaufort-6 wind by centimetres to decimetres at its outer branches, and by millimetres to
//    centimetres in a Beaufort-3 breeze; the birch by decimetres to metres in the strong wind.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "sim_fixtures.hpp"

namespace treecage {
namespace {

// Tip compliance δ/P of a cantilever clamped at the skeleton's base with the skeleton's radius
// profile, by the unit-load method (exact for Euler–Bernoulli; midpoint rule, 64 per segment).
double beam_tip_compliance(const std::vector<SkeletonPoint>& skeleton, double elastic_modulus) {
    double length = 0.0;
    for (std::size_t i = 0; i + 1 < skeleton.size(); ++i)
        length += glm::length(skeleton[i + 1].position - skeleton[i].position);
    double x = 0.0, compliance = 0.0;
    for (std::size_t i = 0; i + 1 < skeleton.size(); ++i) {
        const double h = glm::length(skeleton[i + 1].position - skeleton[i].position);
        constexpr int steps = 64;
        for (int q = 0; q < steps; ++q) {
            const double t = (q + 0.5) / steps;
            const double r = skeleton[i].radius + t * (skeleton[i + 1].radius - skeleton[i].radius);
            const double inertia = 0.25 * std::numbers::pi * r * r * r * r;
            const double arm = length - (x + t * h);
            compliance += arm * arm / (elastic_modulus * inertia) * (h / steps);
        }
        x += h;
    }
    return compliance;
}

// The apple preset with its trunk no thicker than `trunk_radius` (the pipe model scales every
// radius of the tree with the trunk's).
TreeModel apple_with_trunk(float trunk_radius) {
    Result<TreeParameters> parameters = preset_parameters("apple");
    EXPECT_TRUE(parameters.ok());
    parameters->trunk_radius = std::min(parameters->trunk_radius, trunk_radius);
    GenerateOptions options;
    options.detail = 0.25f;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    EXPECT_TRUE(tree.ok()) << (tree ? "" : tree.error().message);
    return std::move(*tree);
}

TEST(PresetSway, ATipLoadDeflectsEveryCageAsItsCantileverAndNothingElseHoldsItBack) {
    const test::RiggedTree tree = test::rig_tree(test::preset_tree("apple"), 4);
    const SpringModel& m = *tree.springs;
    ASSERT_GT(m.cage_count(), 100u);
    // P per cage so that it deflects by 1e-3 of its length (small: linear, no rotation).
    std::vector<float> force(3 * m.vertex_count(), 0.0f);
    std::vector<glm::vec3> direction(m.cage_count());
    for (std::size_t c = 0; c < m.cage_count(); ++c) {
        const SpringCage& cage = m.cages()[c];
        glm::vec3 across = glm::cross(cage.rest_axis, glm::vec3(0, 0, 1));
        if (glm::length(across) < 0.3f) across = glm::cross(cage.rest_axis, glm::vec3(1, 0, 0));
        direction[c] = glm::normalize(across);
        const float load = 1e-3f * cage.length * cage.bending_stiffness;
        for (std::uint32_t k = cage.vertex_count - 4; k < cage.vertex_count; ++k)
            for (int i = 0; i < 3; ++i)
                force[3 * (cage.first_vertex + k) + i] = 0.25f * load * direction[c][i];
    }
    const WindField calm = test::make_wind(WindSettings::calm());
    SpringSimulation sim(m, 1);
    SpringLoads loads;
    loads.external_force = force;
    ASSERT_TRUE(sim.advance_to(25.0, calm, loads).ok());

    const double E = m.settings().elastic_modulus * m.settings().stiffness_scale;
    for (std::size_t c = 0; c < m.cage_count(); ++c) {
        const SpringCage& cage = m.cages()[c];
        const double load = 1e-3 * cage.length * cage.bending_stiffness;
        const double own =
            glm::dot(test::tip_centroid(m, sim.controls(), c), direction[c]);  // relative
        // The own spring's deflection P/k (the matched step's stiffness is within (ω·dt)²/12
        // ≈ 1.2% of k at the ceiling).
        EXPECT_NEAR(own / (1e-3 * cage.length), 1.0, 0.03) << "cage " << c;
        // Rayleigh–Ritz bounds the stiffness from above: never softer than the beam.
        const double beam =
            load * beam_tip_compliance(tree.model.branches[cage.branch].skeleton, E);
        EXPECT_LE(own, 1.03 * beam) << "cage " << c;
        // Twigs (order 4) taper mildly (tip/base radius ≥ 0.45): there the tip-load shape is
        // within 1.35× of the exact beam (1.25× for a linear 2:1 taper).
        if (tree.model.branches[cage.branch].order == 4) {
            EXPECT_GE(own, beam / 1.35) << "cage " << c;
        }
    }
}

// Peak absolute displacement of the cages' tip rings (order ≥ 3: the outer branches, with the
// twigs they carry) over 10 s after a 3 s warm-up, sampled at 30 Hz.
double outer_peak(const test::RiggedTree& tree, const WindSettings& settings) {
    const SpringModel& m = *tree.springs;
    const WindField wind = test::make_wind(settings, 1);
    SpringSimulation sim(m, 1);
    EXPECT_TRUE(sim.advance_to(3.0, wind).ok());
    double peak = 0.0;
    for (int f = 1; f <= 300; ++f) {
        EXPECT_TRUE(sim.advance_to(3.0 + f / 30.0, wind).ok());
        const std::vector<float> d = test::absolute_displacements(*tree.binding, sim);
        for (std::size_t c = 0; c < m.cage_count(); ++c)
            if (tree.model.branches[m.cages()[c].branch].order >= 3)
                peak =
                    std::max(peak, static_cast<double>(glm::length(test::tip_centroid(m, d, c))));
    }
    return peak;
}

// A 3.6 m apple tree (semi-dwarf, ~10 years) has a trunk 10–15 cm in diameter; its one- and
// two-year shoots are 4–10 mm thick. With a 12 cm trunk the preset's twigs are 5.6 mm at the tip
// and 8–11 mm at the base, the trunk sways at 4.4 Hz and the limbs at 3 Hz (physical), as fruit
// trees do (2–5 Hz). Beam estimate of a 30 cm outer shoot, 8 mm at the base (k ≈ 3EI/L³ ≈ 40 N/m
// at E = 2 GPa) under the drag of its ten 25 cm² leaves at 10 m/s (≈ 0.3 N, folded): ~1 cm of
// its own, on top of its limb's motion, ×2–3 in the gusts — centimetres to a decimetre; in a
// 3 m/s breeze the load is ~10× smaller.
TEST(PresetSway, AnAppleTreeOfRealProportionsMovesVisiblyInAStrongWind) {
    const test::RiggedTree tree = test::rig_tree(apple_with_trunk(0.06f), 3);
    const double breeze = outer_peak(tree, WindSettings::breeze());
    const double strong = outer_peak(tree, WindSettings::strong());
    EXPECT_GT(breeze, 0.002);
    EXPECT_LT(breeze, 0.03);
    EXPECT_GT(strong, 0.03);
    EXPECT_LT(strong, 0.3);
}

// The birch (14 m, slender) in the same strong wind: its crown moves by decimetres to a metre or
// two (a 14 m tree leaning by a few degrees).
TEST(PresetSway, TheBirchMovesByDecimetresInAStrongWind) {
    const test::RiggedTree tree = test::rig_tree(test::preset_tree("birch"), 3);
    const double strong = outer_peak(tree, WindSettings::strong());
    EXPECT_GT(strong, 0.3);
    EXPECT_LT(strong, 2.5);
}

}  // namespace
}  // namespace treecage
