// Siblings do not sway in lockstep: two branches on the same trunk, hit by the same gust, have
// tip trajectories that correlate below 0.9 (different natural frequencies, their own noise
// samples, gust fronts reaching them at different times).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "sim_fixtures.hpp"

namespace treecage {
namespace {

// A trunk with two limbs from the same height, one pointing +Z and one −Z (across a wind along
// +X), of different lengths.
TreeModel siblings() {
    TreeModel model;
    test::add_tube_branch(model, {0, 0, 0}, {0, 6, 0}, 0.08f, 0.04f, Branch::no_parent, 0.0f);
    test::add_tube_branch(model, {0, 4.2f, 0}, {0, 4.8f, 1.9f}, 0.02f, 0.01f, 0, 0.7f);
    test::add_tube_branch(model, {0, 4.2f, 0}, {0, 4.6f, -2.5f}, 0.02f, 0.01f, 0, 0.7f);
    return model;
}

double correlation(const std::vector<double>& a, const std::vector<double>& b) {
    const double n = static_cast<double>(a.size());
    double ma = 0.0, mb = 0.0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        ma += a[i] / n;
        mb += b[i] / n;
    }
    double ab = 0.0, aa = 0.0, bb = 0.0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        ab += (a[i] - ma) * (b[i] - mb);
        aa += (a[i] - ma) * (a[i] - ma);
        bb += (b[i] - mb) * (b[i] - mb);
    }
    return ab / std::sqrt(aa * bb);
}

double mean(const std::vector<double>& v, std::size_t begin, std::size_t end) {
    double sum = 0.0;
    for (std::size_t i = begin; i < end; ++i)
        sum += v[i];
    return sum / static_cast<double>(end - begin);
}

TEST(Desync, SiblingsHitByTheSameGustDoNotSwayInLockstep) {
    const test::RiggedTree tree = test::rig_tree(siblings(), 2);
    ASSERT_EQ(tree.springs->cage_count(), 3u);
    WindSettings settings = WindSettings::strong();
    settings.gusts.rate = 0.05f;  // gusts far apart, so one window holds one gust
    const WindField wind = test::make_wind(settings, 11);

    // The first strong gust at the trunk after a 10 s spin-up.
    const glm::vec3 trunk_point = tree.springs->cages()[0].wind_point;
    double gust = -1.0;
    for (double t = 10.0; t < 600.0 && gust < 0.0; t += 0.1)
        if (wind.gust_factor(trunk_point, t) > 0.6f * settings.gusts.strength) gust = t;
    ASSERT_GT(gust, 0.0) << "no gust in ten minutes";

    // Tip trajectories (each limb's own deflection, downwind) from 6 s before the gust's peak
    // region to 6 s after, at 60 Hz.
    SpringSimulation sim(*tree.springs, 1);
    ASSERT_TRUE(sim.advance_to(gust - 6.0, wind).ok());
    std::vector<double> a, b;
    for (int i = 1; i <= 12 * 60; ++i) {
        ASSERT_TRUE(sim.advance_to(gust - 6.0 + i / 60.0, wind).ok());
        a.push_back(test::tip_centroid(*tree.springs, sim.controls(), 1).x);
        b.push_back(test::tip_centroid(*tree.springs, sim.controls(), 2).x);
    }
    // Both respond to the gust: pushed further downwind during it than before it.
    const std::size_t before = 4 * 60, during_begin = 6 * 60, during_end = 9 * 60;
    EXPECT_GT(mean(a, during_begin, during_end), 1.3 * mean(a, 0, before));
    EXPECT_GT(mean(b, during_begin, during_end), 1.3 * mean(b, 0, before));
    EXPECT_GT(mean(a, 0, before), 0.0);
    EXPECT_GT(mean(b, 0, before), 0.0);
    EXPECT_LT(correlation(a, b), 0.9);
}

}  // namespace
}  // namespace treecage
