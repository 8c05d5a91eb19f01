// Long-run stability: an hour of storm with gusts on every tree preset stays finite, keeps its
// energy bounded and never inverts a cage; the stiffest rig is stable at every frame rate from
// 24 to 240 fps (and, the steps being fixed, moves identically at all of them). Only the
// springs run (no mesh deformation): this is about the integrator. Run it in Release.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include "sim_fixtures.hpp"

namespace treecage {
namespace {

struct HourResult {
    bool finite = true;
    double min_volume_ratio = 1e30;  // deformed / rest signed volume, smallest over the hour
    double first_half_peak_energy = 0.0, second_half_peak_energy = 0.0;
    double peak_displacement_per_length = 0.0;  // |d| over the cage's branch length
};

HourResult storm_hour(const test::RiggedTree& tree, double seconds) {
    const WindField storm = test::make_wind(WindSettings::storm(), 2024);
    SpringSimulation sim(*tree.springs, 1);
    const SpringModel& springs = *tree.springs;
    const std::size_t cages = springs.cage_count();
    std::vector<double> rest_volume(cages);
    for (std::size_t c = 0; c < cages; ++c)
        rest_volume[c] = test::signed_volume(tree.rig, tree.rig.rest_vertices, c);
    HourResult out;
    std::vector<float> positions(3 * springs.vertex_count());
    const int checks = static_cast<int>(seconds * 4.0);  // every 0.25 s, a gust rises in 0.8 s
    for (int i = 1; i <= checks; ++i) {
        EXPECT_TRUE(sim.advance_to(i / 4.0, storm).ok());
        for (float x : sim.controls())
            out.finite = out.finite && std::isfinite(x);
        for (float v : sim.velocities())
            out.finite = out.finite && std::isfinite(v);
        if (!out.finite) return out;
        cage_positions_from_controls(*tree.binding, sim.controls(), positions);
        for (std::size_t c = 0; c < cages; ++c) {
            out.min_volume_ratio = std::min(
                out.min_volume_ratio, test::signed_volume(tree.rig, positions, c) / rest_volume[c]);
            const SpringCage& cage = springs.cages()[c];
            for (std::uint32_t k = 0; k < cage.vertex_count; ++k) {
                const float* d = sim.controls().data() + 3 * (cage.first_vertex + k);
                out.peak_displacement_per_length = std::max(
                    out.peak_displacement_per_length,
                    double(std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])) / cage.length);
            }
        }
        if (i % 4 == 0) {
            const double energy = sim.energy();
            double& peak =
                2 * i <= checks ? out.first_half_peak_energy : out.second_half_peak_energy;
            peak = std::max(peak, energy);
        }
    }
    return out;
}

void expect_stable(const HourResult& r, const char* name) {
    EXPECT_TRUE(r.finite) << name;
    EXPECT_GT(r.min_volume_ratio, 0.0) << name << ": a cage inverted";
    EXPECT_GT(r.first_half_peak_energy, 0.0) << name;
    // Stationary forcing: no drift, no growth (an unstable step would grow exponentially).
    EXPECT_LT(r.second_half_peak_energy, 3.0 * r.first_half_peak_energy) << name;
    EXPECT_LT(r.peak_displacement_per_length, 1.0) << name;
}

TEST(StormHour, AppleStaysFiniteBoundedAndUninverted) {
    const test::RiggedTree tree = test::rig_tree(test::preset_tree("apple", 0.1f), 3);
    const HourResult r = storm_hour(tree, 3600.0);
    expect_stable(r, "apple");
    RecordProperty("min_volume_ratio", std::to_string(r.min_volume_ratio));
}

TEST(StormHour, BirchStaysFiniteBoundedAndUninverted) {
    const test::RiggedTree tree = test::rig_tree(test::preset_tree("birch", 0.1f), 2);
    const HourResult r = storm_hour(tree, 3600.0);
    expect_stable(r, "birch");
    RecordProperty("min_volume_ratio", std::to_string(r.min_volume_ratio));
}

TEST(StormHour, TheStiffestRigIsStableAtEveryFrameRate) {
    // Every cage of the apple's full rig sits at the frequency ceiling: the stiffest springs.
    const test::RiggedTree tree = test::rig_tree(test::preset_tree("apple", 0.1f), 4);
    const WindField storm = test::make_wind(WindSettings::storm(), 5);
    std::vector<float> reference;
    for (double fps : {24.0, 25.0, 30.0, 50.0, 60.0, 90.0, 120.0, 144.0, 240.0}) {
        SpringSimulation sim(*tree.springs, 1);
        const int frames = static_cast<int>(std::lround(20.0 * fps));  // 20 s each
        double first_peak = 0.0, second_peak = 0.0;
        for (int f = 1; f <= frames; ++f) {
            ASSERT_TRUE(sim.advance_to(f / fps, storm).ok());
            if (f % static_cast<int>(fps) == 0)
                (2 * f <= frames ? first_peak : second_peak) =
                    std::max(2 * f <= frames ? first_peak : second_peak, sim.energy());
        }
        for (float x : sim.controls())
            ASSERT_TRUE(std::isfinite(x)) << fps << " fps";
        // A step that blows up grows the energy by orders of magnitude from one half to the next.
        EXPECT_GT(first_peak, 0.0) << fps << " fps";
        EXPECT_LT(second_peak, 3.0 * first_peak) << fps << " fps";
        if (reference.empty()) {
            reference.assign(sim.controls().begin(), sim.controls().end());
        } else {
            EXPECT_EQ(std::memcmp(reference.data(), sim.controls().data(), reference.size() * 4), 0)
                << fps << " fps moved differently from 24 fps";
        }
    }
}

}  // namespace
}  // namespace treecage
