// Soak: one simulated hour of storm with gusts on every preset at full size — the default tree
// (detail 1, leaves on) with the rig a wind bake builds (TimelineSettings' default: cages three
// levels deep, or as deep as the tree is when it is shallower). Every
// second of the hour: every control and velocity finite, no cage inverted (each cage's signed
// volume stays positive), and the largest displacement over branch length is recorded; every
// 10 s the energy, which must stay bounded: under stationary forcing the second half-hour's
// peak stays below 3× the first's (an unstable or drifting integrator grows without bound).
// Springs only (no mesh deformation): this is about the integrator. Run it in Release.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "sim_fixtures.hpp"
#include "treecage/engine/timeline.hpp"

namespace treecage {
namespace {

int highest_order(const TreeModel& model) {
    int order = 1;
    for (const Branch& branch : model.branches)
        order = std::max(order, branch.order);
    return order;
}

class Soak : public ::testing::TestWithParam<std::string> {};

TEST_P(Soak, AnHourOfStormStaysFiniteBoundedAndUninverted) {
    TreeModel model = test::preset_tree(GetParam().c_str(), 1.0f, true);
    const int depth = std::min(highest_order(model), TimelineSettings{}.rig.depth);
    const test::RiggedTree tree = test::rig_tree(std::move(model), depth);
    const SpringModel& springs = *tree.springs;
    const std::size_t cages = springs.cage_count();
    ASSERT_EQ(cages, tree.rig.cages.size());
    // Full size: every branch down to the rig's depth has its own cage.
    std::size_t caged_branches = 0;
    for (const Branch& branch : tree.model.branches)
        caged_branches += branch.order <= depth;
    EXPECT_EQ(caged_branches, cages);

    std::vector<double> rest_volume(cages);
    for (std::size_t c = 0; c < cages; ++c) {
        rest_volume[c] = test::signed_volume(tree.rig, tree.rig.rest_vertices, c);
        ASSERT_GT(rest_volume[c], 0.0) << "cage " << c;
    }
    const WindField storm = test::make_wind(WindSettings::storm(), 2026);
    SpringSimulation sim(springs, 1);
    std::vector<float> positions(3 * springs.vertex_count());
    double min_volume_ratio = 1e30, peak_displacement_per_length = 0.0;
    double first_half_peak = 0.0, second_half_peak = 0.0;
    constexpr int seconds = 3600;
    for (int s = 1; s <= seconds; ++s) {
        ASSERT_TRUE(sim.advance_to(s, storm).ok()) << "at " << s << " s";
        bool finite = true;
        for (float x : sim.controls())
            finite = finite && std::isfinite(x);
        for (float v : sim.velocities())
            finite = finite && std::isfinite(v);
        ASSERT_TRUE(finite) << GetParam() << ": not finite at " << s << " s";
        cage_positions_from_controls(*tree.binding, sim.controls(), positions);
        for (std::size_t c = 0; c < cages; ++c) {
            const double ratio = test::signed_volume(tree.rig, positions, c) / rest_volume[c];
            ASSERT_GT(ratio, 0.0) << GetParam() << ": cage " << c << " inverted at " << s << " s";
            min_volume_ratio = std::min(min_volume_ratio, ratio);
            const SpringCage& cage = springs.cages()[c];
            for (std::uint32_t k = 0; k < cage.vertex_count; ++k) {
                const float* d = sim.controls().data() + 3 * (cage.first_vertex + k);
                peak_displacement_per_length = std::max(
                    peak_displacement_per_length,
                    std::sqrt(double(d[0]) * d[0] + double(d[1]) * d[1] + double(d[2]) * d[2]) /
                        cage.length);
            }
        }
        if (s % 10 == 0) {
            const double energy = sim.energy();
            ASSERT_TRUE(std::isfinite(energy));
            double& peak = 2 * s <= seconds ? first_half_peak : second_half_peak;
            peak = std::max(peak, energy);
        }
    }
    EXPECT_GT(first_half_peak, 0.0) << "the storm must move the tree";
    EXPECT_LT(second_half_peak, 3.0 * first_half_peak) << GetParam();
    // Reported, not asserted: the birch's depth-3 rig moves a twig cage's vertex by 1.9× its
    // branch length in this storm (open, see docs/reliability.md); the apple stays below 1.
    RecordProperty("cages", std::to_string(cages));
    RecordProperty("min_volume_ratio", std::to_string(min_volume_ratio));
    RecordProperty("peak_displacement_per_length", std::to_string(peak_displacement_per_length));
}

INSTANTIATE_TEST_SUITE_P(EveryPreset, Soak, ::testing::ValuesIn(preset_names()),
                         [](const auto& param_info) { return param_info.param; });

}  // namespace
}  // namespace treecage
