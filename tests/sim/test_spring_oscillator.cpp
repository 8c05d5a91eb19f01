// One branch is a damped oscillator: its natural frequency and its decay, measured from the
// simulated motion, match the cantilever's analytic values.

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/sim/spring_simulation.hpp"

namespace treecage {
namespace {

constexpr double pi = std::numbers::pi;

struct OneBranch {
    TreeModel model;
    CageRig rig;
    std::unique_ptr<Binding> binding;
    std::unique_ptr<SpringModel> springs;
};

// A straight uniform vertical branch of radius r and length L, its one box cage.
OneBranch one_branch(float radius, float length, const SpringSettings& settings) {
    OneBranch b;
    test::add_tube_branch(b.model, {0, 0, 0}, {0, length, 0}, radius, radius, Branch::no_parent,
                          0.0f, 12, 8);
    CageRigOptions options;
    options.depth = 1;
    Result<CageRig> rig = build_cage_rig(b.model, options);
    EXPECT_TRUE(rig.ok()) << (rig ? "" : rig.error().message);
    b.rig = std::move(*rig);
    Result<Binding> binding = build_binding(b.model.mesh, b.rig, {});
    EXPECT_TRUE(binding.ok()) << (binding ? "" : binding.error().message);
    b.binding = std::make_unique<Binding>(std::move(*binding));
    Result<SpringModel> springs = SpringModel::build(b.model, b.rig, *b.binding, settings);
    EXPECT_TRUE(springs.ok()) << (springs ? "" : springs.error().message);
    b.springs = std::make_unique<SpringModel>(std::move(*springs));
    return b;
}

struct Measured {
    double damped_frequency = 0.0;  // Hz
    double decay_rate = 0.0;        // 1/s, the envelope's exponent ζω
};

// Pulls the tip ring aside by `amplitude` along x, releases it in still air and measures the
// period (upward zero crossings, interpolated) and the decay (successive peaks).
Measured release_tip(const SpringModel& springs, double amplitude, double seconds) {
    SpringSimulation sim(springs, 1);
    const std::size_t floats = 3 * springs.vertex_count();
    std::vector<float> controls(floats, 0.0f), velocities(floats, 0.0f);
    const SpringCage& cage = springs.cages()[0];
    for (std::uint32_t k = 4; k < cage.vertex_count; ++k)
        controls[3 * (cage.first_vertex + k)] = static_cast<float>(amplitude);
    EXPECT_TRUE(sim.set_state(controls, velocities).ok());
    Result<WindField> calm = WindField::create(WindSettings::calm(), 1);
    const double dt = springs.substep();
    const std::size_t tip = 3 * (cage.first_vertex + cage.vertex_count - 1);
    std::vector<double> x;
    for (std::size_t step = 1; static_cast<double>(step) * dt <= seconds; ++step) {
        EXPECT_TRUE(sim.advance_to(static_cast<double>(step) * dt, *calm).ok());
        x.push_back(sim.controls()[tip]);
    }
    std::vector<double> crossings, peaks;
    for (std::size_t i = 1; i + 1 < x.size(); ++i) {
        if (x[i - 1] < 0.0 && x[i] >= 0.0)
            crossings.push_back(static_cast<double>(i - 1) + (-x[i - 1]) / (x[i] - x[i - 1]));
        if (x[i] > x[i - 1] && x[i] >= x[i + 1] && x[i] > 0.0) peaks.push_back(x[i]);
    }
    Measured m;
    EXPECT_GE(crossings.size(), 4u);
    EXPECT_GE(peaks.size(), 4u);
    if (crossings.size() < 2 || peaks.size() < 2) return m;
    const double period =
        (crossings.back() - crossings.front()) * dt / static_cast<double>(crossings.size() - 1);
    m.damped_frequency = 1.0 / period;
    m.decay_rate =
        std::log(peaks.front() / peaks.back()) / (static_cast<double>(peaks.size() - 1) * period);
    return m;
}

TEST(SpringOscillator, FrequencyAndDecayMatchTheCantilever) {
    SpringSettings settings;
    settings.max_frequency = 500.0f;  // far above: the test is about the physics, not the cap
    const float radius = 0.02f, length = 3.0f;
    const OneBranch b = one_branch(radius, length, settings);

    // The analytic values, from the documented model: Rayleigh–Ritz with the tip-load shape
    // ψ(s) = s²(3 − s)/2 gives k = 3EI/L³ and m = (33/140)·ρπr²L for a uniform branch, with
    // E the effective modulus (elastic_modulus × stiffness_scale).
    const double E = double(settings.elastic_modulus) * settings.stiffness_scale;
    const double rho = settings.wood_density;
    const double I = pi * std::pow(radius, 4) / 4.0, A = pi * radius * radius;
    const double k = 3.0 * E * I / std::pow(length, 3);
    const double m = 33.0 / 140.0 * rho * A * length;
    const double omega = std::sqrt(k / m);
    const double zeta = settings.damping_ratio;
    const double f_damped = omega * std::sqrt(1.0 - zeta * zeta) / (2.0 * pi);
    // Euler–Bernoulli's exact first mode of a clamped–free beam (β₁L = 1.8751): the Rayleigh
    // estimate is 1.4% above it, so the simulation must land within 2% of beam theory too.
    const double f_beam = 1.8751 * 1.8751 / (2.0 * pi) * std::sqrt(E * I / (rho * A)) /
                          (length * length) * std::sqrt(1.0 - zeta * zeta);

    const Measured measured = release_tip(*b.springs, 0.002, 6.0);
    EXPECT_NEAR(measured.damped_frequency, f_damped, 0.02 * f_damped);
    EXPECT_NEAR(measured.damped_frequency, f_beam, 0.02 * f_beam);
    EXPECT_NEAR(measured.decay_rate, zeta * omega, 0.02 * zeta * omega);
}

TEST(SpringOscillator, FrequencyScalesAsRadiusOverLengthSquared) {
    SpringSettings settings;
    settings.max_frequency = 500.0f;
    const Measured base = release_tip(*one_branch(0.02f, 3.0f, settings).springs, 0.002, 6.0);
    const Measured thick = release_tip(*one_branch(0.04f, 3.0f, settings).springs, 0.002, 4.0);
    const Measured long_ = release_tip(*one_branch(0.02f, 6.0f, settings).springs, 0.002, 20.0);
    // f ∝ r / L²: twice as thick is twice as fast, twice as long four times slower.
    EXPECT_NEAR(thick.damped_frequency / base.damped_frequency, 2.0, 0.02 * 2.0);
    EXPECT_NEAR(base.damped_frequency / long_.damped_frequency, 4.0, 0.02 * 4.0);
}

TEST(SpringOscillator, StiffBranchesAreCappedSoftlyAtTheCeiling) {
    SpringSettings settings;                                     // default ceiling
    const OneBranch stubby = one_branch(0.05f, 0.5f, settings);  // physically ~700 Hz
    const SpringCage& cage = stubby.springs->cages()[0];
    EXPECT_GT(cage.physical_frequency, 10.0f * settings.max_frequency);
    EXPECT_LE(cage.natural_frequency, settings.max_frequency);
    EXPECT_GT(cage.natural_frequency, 0.95f * settings.max_frequency);
    const Measured measured = release_tip(*stubby.springs, 0.0005, 3.0);
    const double zeta = settings.damping_ratio;
    const double expected = cage.natural_frequency * std::sqrt(1.0 - zeta * zeta);
    EXPECT_NEAR(measured.damped_frequency, expected, 0.02 * expected);
}

}  // namespace
}  // namespace treecage
