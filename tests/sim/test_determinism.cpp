// Determinism: the same seed gives the same bits, on any thread count and at any frame rate;
// a saved state restores and continues bit for bit; bad states are refused.

#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "sim_fixtures.hpp"

namespace treecage {
namespace {

struct Snapshot {
    std::vector<float> controls, velocities;
    std::uint64_t steps = 0;
};

Snapshot snapshot(const SpringSimulation& sim) {
    return {{sim.controls().begin(), sim.controls().end()},
            {sim.velocities().begin(), sim.velocities().end()},
            sim.step_count()};
}

bool same_bits(const Snapshot& a, const Snapshot& b) {
    return a.steps == b.steps && a.controls.size() == b.controls.size() &&
           std::memcmp(a.controls.data(), b.controls.data(), a.controls.size() * 4) == 0 &&
           std::memcmp(a.velocities.data(), b.velocities.data(), a.velocities.size() * 4) == 0;
}

// Runs a simulation frame by frame at `fps` to `seconds`.
Snapshot run(const SpringModel& springs, const WindField& wind, int threads, double fps,
             double seconds) {
    SpringSimulation sim(springs, threads);
    const int frames = static_cast<int>(seconds * fps + 0.5);
    for (int f = 1; f <= frames; ++f)
        EXPECT_TRUE(sim.advance_to(f / fps, wind).ok());
    return snapshot(sim);
}

class Determinism : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        tree_ = new test::RiggedTree(test::rig_tree(test::preset_tree("apple"), 3));
        wind_ = new WindField(test::make_wind(WindSettings::storm(), 42));
    }
    static void TearDownTestSuite() {
        delete tree_;
        delete wind_;
    }
    static test::RiggedTree* tree_;
    static WindField* wind_;
};
test::RiggedTree* Determinism::tree_ = nullptr;
WindField* Determinism::wind_ = nullptr;

TEST_F(Determinism, TwoRunsAreBitIdentical) {
    const Snapshot a = run(*tree_->springs, *wind_, 1, 30.0, 20.0);
    const Snapshot b = run(*tree_->springs, *wind_, 1, 30.0, 20.0);
    EXPECT_TRUE(same_bits(a, b));
    // And the state did move (the comparison is not between two resting trees).
    float moved = 0.0f;
    for (float x : a.controls)
        moved = std::max(moved, std::abs(x));
    EXPECT_GT(moved, 1e-3f);
}

TEST_F(Determinism, OneThreadAndTwoThreadsAreBitIdentical) {
    const Snapshot one = run(*tree_->springs, *wind_, 1, 30.0, 20.0);
    const Snapshot two = run(*tree_->springs, *wind_, 2, 30.0, 20.0);
    EXPECT_TRUE(same_bits(one, two));
}

TEST_F(Determinism, TheFrameRateDoesNotChangeTheMotion) {
    // Fixed internal steps: 24 and 240 frames per second take the same steps.
    const Snapshot slow = run(*tree_->springs, *wind_, 1, 24.0, 10.0);
    const Snapshot fast = run(*tree_->springs, *wind_, 1, 240.0, 10.0);
    EXPECT_TRUE(same_bits(slow, fast));
}

TEST_F(Determinism, OtherSeedOtherMotion) {
    const WindField other = test::make_wind(WindSettings::storm(), 43);
    const Snapshot a = run(*tree_->springs, *wind_, 1, 30.0, 10.0);
    const Snapshot b = run(*tree_->springs, other, 1, 30.0, 10.0);
    EXPECT_FALSE(same_bits(a, b));
}

TEST_F(Determinism, SaveRestoreContinuesIdentically) {
    SpringSimulation original(*tree_->springs, 1);
    for (int f = 1; f <= 300; ++f)
        ASSERT_TRUE(original.advance_to(f / 30.0, *wind_).ok());
    std::vector<std::byte> saved;
    original.save_state(saved);
    for (int f = 301; f <= 600; ++f)
        ASSERT_TRUE(original.advance_to(f / 30.0, *wind_).ok());

    // A fresh simulation restored from the bytes, on two threads, continues to the same bits.
    SpringSimulation restored(*tree_->springs, 2);
    ASSERT_TRUE(restored.restore_state(saved).ok());
    EXPECT_DOUBLE_EQ(restored.time(), 10.0);
    for (int f = 301; f <= 600; ++f)
        ASSERT_TRUE(restored.advance_to(f / 30.0, *wind_).ok());
    EXPECT_TRUE(same_bits(snapshot(original), snapshot(restored)));
    // The interpolated controls between steps agree too.
    std::vector<float> a(original.controls().size()), b(a.size());
    original.write_controls(a);
    restored.write_controls(b);
    EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * 4), 0);
}

TEST_F(Determinism, BadStatesAreRefusedAndChangeNothing) {
    SpringSimulation sim(*tree_->springs, 1);
    ASSERT_TRUE(sim.advance_to(2.0, *wind_).ok());
    std::vector<std::byte> saved;
    sim.save_state(saved);
    const Snapshot before = snapshot(sim);

    std::vector<std::byte> truncated(saved.begin(), saved.end() - 4);
    EXPECT_FALSE(sim.restore_state(truncated).ok());
    std::vector<std::byte> bad_magic = saved;
    bad_magic[0] = std::byte{'X'};
    EXPECT_FALSE(sim.restore_state(bad_magic).ok());
    std::vector<std::byte> nan = saved;
    const float not_a_number = std::nanf("");
    std::memcpy(nan.data() + nan.size() - 4, &not_a_number, 4);
    Status nan_status = sim.restore_state(nan);
    ASSERT_FALSE(nan_status.ok());
    EXPECT_NE(nan_status.error().message.find("non-finite"), std::string::npos);

    // A state of another model (another rig of the same tree) is refused.
    const test::RiggedTree other = test::rig_tree(test::preset_tree("apple"), 2);
    SpringSimulation other_sim(*other.springs, 1);
    EXPECT_FALSE(other_sim.restore_state(saved).ok());

    EXPECT_TRUE(same_bits(before, snapshot(sim)));
}

TEST_F(Determinism, AdvancingBackwardsOrByNaNIsAnError) {
    SpringSimulation sim(*tree_->springs, 1);
    ASSERT_TRUE(sim.advance_to(1.0, *wind_).ok());
    EXPECT_FALSE(sim.advance_to(0.5, *wind_).ok());
    EXPECT_FALSE(sim.advance_to(std::nan(""), *wind_).ok());
    EXPECT_FALSE(sim.advance(-1.0, *wind_).ok());
    EXPECT_DOUBLE_EQ(sim.time(), 1.0);
}

}  // namespace
}  // namespace treecage
