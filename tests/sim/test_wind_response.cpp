// How a tree answers the wind: deflection grows with speed, thick and stiff branches bend less
// (as a cantilever says), the tree comes back to rest when the wind stops, and a child branch
// is dragged along by its parent and lags it.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "sim_fixtures.hpp"

namespace treecage {
namespace {

// Trunk, a limb and a twig on it, slender enough that every cage sways below the frequency
// ceiling (so the comparisons are about physics, not the cap). Branches lie in the XY plane;
// the tests blow along +Z, across all of them.
TreeModel slender_tree(float radius_scale) {
    TreeModel model;
    const float s = radius_scale;
    test::add_tube_branch(model, {0, 0, 0}, {0, 6, 0}, 0.07f * s, 0.035f * s, Branch::no_parent,
                          0.0f);
    test::add_tube_branch(model, {0, 4.2f, 0}, {2.2f, 4.9f, 0}, 0.018f * s, 0.009f * s, 0, 0.7f);
    test::add_tube_branch(model, {1.32f, 4.62f, 0}, {1.75f, 5.72f, 0}, 0.004f * s, 0.002f * s, 1,
                          0.6f);
    return model;
}

WindSettings steady_wind(float speed) {
    WindSettings wind = WindSettings::breeze();
    wind.direction = {0, 0, 1};
    wind.mean_speed = speed;
    wind.turbulence.intensity = 0.0f;
    wind.gusts.rate = 0.0f;
    return wind;
}

// Mean downwind (z) absolute displacement of each cage's tip ring over `seconds` after
// `warmup` seconds, sampled at 30 Hz.
std::vector<double> mean_downwind_tips(const test::RiggedTree& tree, const WindField& wind,
                                       double warmup, double seconds) {
    SpringSimulation sim(*tree.springs, 1);
    EXPECT_TRUE(sim.advance_to(warmup, wind).ok());
    std::vector<double> sum(tree.springs->cage_count(), 0.0);
    const int frames = static_cast<int>(seconds * 30.0);
    for (int f = 1; f <= frames; ++f) {
        EXPECT_TRUE(sim.advance_to(warmup + f / 30.0, wind).ok());
        const std::vector<float> d = test::absolute_displacements(*tree.binding, sim);
        for (std::size_t c = 0; c < sum.size(); ++c)
            sum[c] += test::tip_centroid(*tree.springs, d, c).z;
    }
    for (double& s : sum)
        s /= frames;
    return sum;
}

// Settled deflection of each cage's own tip ring relative to its carried rest (the control),
// downwind, in a steady wind.
std::vector<double> static_own_deflections(const test::RiggedTree& tree, float speed) {
    const WindField wind = test::make_wind(steady_wind(speed));
    SpringSimulation sim(*tree.springs, 1);
    EXPECT_TRUE(sim.advance_to(40.0, wind).ok());
    std::vector<double> out;
    for (std::size_t c = 0; c < tree.springs->cage_count(); ++c)
        out.push_back(test::tip_centroid(*tree.springs, sim.controls(), c).z);
    return out;
}

TEST(WindResponse, CagesOfTheTestTreeSwayBelowTheCeiling) {
    const test::RiggedTree tree = test::rig_tree(slender_tree(1.0f), 3);
    ASSERT_EQ(tree.springs->cage_count(), 3u);
    for (const SpringCage& cage : tree.springs->cages())
        EXPECT_LT(cage.physical_frequency, 0.4f * tree.springs->settings().max_frequency)
            << "cage " << &cage - tree.springs->cages().data();
}

TEST(WindResponse, MeanDownwindDeflectionGrowsWithWindSpeed) {
    const test::RiggedTree tree = test::rig_tree(slender_tree(1.0f), 3);
    std::vector<std::vector<double>> by_speed;
    for (float speed : {2.0f, 4.0f, 8.0f, 16.0f}) {
        WindSettings settings = WindSettings::breeze();  // turbulence and gusts on
        settings.direction = {0, 0, 1};
        settings.mean_speed = speed;
        by_speed.push_back(mean_downwind_tips(tree, test::make_wind(settings), 5.0, 30.0));
    }
    for (std::size_t c = 0; c < tree.springs->cage_count(); ++c) {
        EXPECT_GT(by_speed[0][c], 0.0) << "cage " << c;
        for (std::size_t i = 1; i < by_speed.size(); ++i)
            EXPECT_GT(by_speed[i][c], by_speed[i - 1][c]) << "cage " << c << ", speed step " << i;
    }
}

TEST(WindResponse, ThickerOrStifferBranchesBendLessAsACantilever) {
    // One limb on its own (a branch rig: its base clamped to the rest pose), so nothing but its
    // own cantilever is involved: drag ∝ r (area 2rL), stiffness ∝ E·r⁴, deflection ∝ 1/(E·r³).
    // The frequency ceiling is lifted: it softens stiff branches on purpose (see the next test).
    auto limb = [](float radius_scale, const SpringSettings& settings) {
        test::RiggedTree t;
        t.model = slender_tree(radius_scale);
        CageRigOptions options;
        options.depth = 1;
        Result<CageRig> rig = build_branch_cage_rig(t.model, 1, options);
        EXPECT_TRUE(rig.ok());
        t.rig = std::move(*rig);
        Result<Binding> binding = build_binding(t.model.mesh, t.rig, {});
        EXPECT_TRUE(binding.ok());
        t.binding = std::make_unique<Binding>(std::move(*binding));
        Result<SpringModel> springs = SpringModel::build(t.model, t.rig, *t.binding, settings);
        EXPECT_TRUE(springs.ok());
        t.springs = std::make_unique<SpringModel>(std::move(*springs));
        return t;
    };
    SpringSettings settings;
    settings.max_frequency = 1000.0f;
    SpringSettings stiff_settings = settings;
    stiff_settings.elastic_modulus *= 2.0f;
    const double thin = static_own_deflections(limb(1.0f, settings), 8.0f)[0];
    const double thick = static_own_deflections(limb(1.5f, settings), 8.0f)[0];
    const double stiff = static_own_deflections(limb(1.0f, stiff_settings), 8.0f)[0];
    ASSERT_GT(thin, 0.0);
    EXPECT_NEAR(thick / thin, std::pow(1.5, -3.0), 0.02 * std::pow(1.5, -3.0));
    EXPECT_NEAR(stiff / thin, 0.5, 0.02 * 0.5);
}

TEST(WindResponse, ThickerOrStifferTreesBendLessEverywhere) {
    // The whole tree with the default settings: each cage also rides on its parent's
    // deformation and the frequency ceiling softens the stiffer variants a little, so the
    // ratios are only near the cantilever's; the order holds for every cage.
    SpringSettings stiff_settings;
    stiff_settings.elastic_modulus *= 2.0f;
    const std::vector<double> d_thin =
        static_own_deflections(test::rig_tree(slender_tree(1.0f), 3), 8.0f);
    const std::vector<double> d_thick =
        static_own_deflections(test::rig_tree(slender_tree(1.5f), 3), 8.0f);
    const std::vector<double> d_stiff =
        static_own_deflections(test::rig_tree(slender_tree(1.0f), 3, stiff_settings), 8.0f);
    for (std::size_t c = 0; c < d_thin.size(); ++c) {
        ASSERT_GT(d_thin[c], 0.0) << "cage " << c;
        EXPECT_NEAR(d_thick[c] / d_thin[c], std::pow(1.5, -3.0), 0.1 * std::pow(1.5, -3.0))
            << "cage " << c;
        EXPECT_NEAR(d_stiff[c] / d_thin[c], 0.5, 0.1 * 0.5) << "cage " << c;
    }
}

TEST(WindResponse, ReturnsToRestWithin30SecondsOfTheWindStopping) {
    const test::RiggedTree tree = test::rig_tree(slender_tree(1.0f), 3);
    WindSettings strong = WindSettings::strong();
    strong.direction = {0, 0, 1};
    const WindField wind = test::make_wind(strong);
    const WindField calm = test::make_wind(WindSettings::calm());
    SpringSimulation sim(*tree.springs, 1);
    ASSERT_TRUE(sim.advance_to(20.0, wind).ok());
    float moved = 0.0f;
    for (float x : sim.controls())
        moved = std::max(moved, std::abs(x));
    ASSERT_GT(moved, 0.01f);  // the wind did bend it
    ASSERT_TRUE(sim.advance_to(50.0, calm).ok());
    const float tolerance = 1e-4f * tree_height(tree.model);
    for (float x : sim.controls())
        EXPECT_LT(std::abs(x), tolerance);
    for (float v : sim.velocities())
        EXPECT_LT(std::abs(v), tolerance);
}

TEST(WindResponse, AChildIsDraggedAlongByItsParentAndLagsIt) {
    const test::RiggedTree tree = test::rig_tree(slender_tree(1.0f), 3);
    const SpringModel& springs = *tree.springs;
    SpringSimulation sim(springs, 1);
    // Pull the trunk's tip ring 5 cm along x, release it in still air.
    std::vector<float> controls(3 * springs.vertex_count(), 0.0f), velocities(controls.size());
    const SpringCage& trunk = springs.cages()[0];
    for (std::uint32_t k = 4; k < trunk.vertex_count; ++k)
        controls[3 * (trunk.first_vertex + k)] = 0.05f;
    ASSERT_TRUE(sim.set_state(controls, velocities).ok());
    const WindField calm = test::make_wind(WindSettings::calm());
    const double dt = springs.substep();
    std::vector<double> trunk_tip, limb_own;
    for (int step = 1; step <= static_cast<int>(4.0 / dt); ++step) {
        ASSERT_TRUE(sim.advance_to(step * dt, calm).ok());
        trunk_tip.push_back(test::tip_centroid(springs, sim.controls(), 0).x);
        limb_own.push_back(test::tip_centroid(springs, sim.controls(), 1).x);
    }
    // The trunk's acceleration by second differences; the limb's own deflection answers it
    // with the opposite sign (inertia), so the two are anti-correlated.
    double cross = 0.0, aa = 0.0, ll = 0.0, peak = 0.0;
    int sign_changes = 0;
    for (std::size_t i = 1; i + 1 < trunk_tip.size(); ++i) {
        const double a = (trunk_tip[i + 1] - 2.0 * trunk_tip[i] + trunk_tip[i - 1]) / (dt * dt);
        cross += a * limb_own[i];
        aa += a * a;
        ll += limb_own[i] * limb_own[i];
        peak = std::max(peak, std::abs(limb_own[i]));
        if (limb_own[i] * limb_own[i - 1] < 0.0) ++sign_changes;
    }
    EXPECT_GT(peak, 1e-3 * 0.05);  // it is not carried rigidly
    EXPECT_LT(cross / std::sqrt(aa * ll), -0.3);
    EXPECT_GE(sign_changes, 4);  // it swings back past its rest: lag and overshoot
}

}  // namespace
}  // namespace treecage
