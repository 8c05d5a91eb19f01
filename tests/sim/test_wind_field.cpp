// The wind field: presets, turbulence statistics, gusts that travel with the wind, determinism,
// and parameter checks that name the field.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <vector>

#include <glm/geometric.hpp>

#include "treecage/sim/wind.hpp"

namespace treecage {
namespace {

WindField make(const WindSettings& settings, std::uint64_t seed = 7) {
    Result<WindField> field = WindField::create(settings, seed);
    EXPECT_TRUE(field.ok()) << (field ? "" : field.error().message);
    return std::move(*field);
}

double mean(const std::vector<double>& v) {
    return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

double standard_deviation(const std::vector<double>& v) {
    const double m = mean(v);
    double sum = 0.0;
    for (double x : v)
        sum += (x - m) * (x - m);
    return std::sqrt(sum / static_cast<double>(v.size()));
}

TEST(WindField, PresetsAreValidAndOrderedBySpeed) {
    const WindSettings presets[] = {WindSettings::calm(), WindSettings::breeze(),
                                    WindSettings::strong(), WindSettings::storm()};
    for (const WindSettings& s : presets)
        EXPECT_TRUE(s.validate().ok());
    EXPECT_EQ(presets[0].mean_speed, 0.0f);
    for (int i = 1; i < 4; ++i) {
        EXPECT_GT(presets[i].mean_speed, presets[i - 1].mean_speed);
        EXPECT_GE(presets[i].gusts.rate, presets[i - 1].gusts.rate);
        EXPECT_GE(presets[i].turbulence.intensity, presets[i - 1].turbulence.intensity);
    }
}

TEST(WindField, CalmAirIsStill) {
    const WindField calm = make(WindSettings::calm());
    for (double t : {0.0, 1.5, 1000.0})
        EXPECT_EQ(glm::length(calm.air_velocity({1, 2, 3}, t, {0, 0, 0})), 0.0f);
}

TEST(WindField, MeanSpeedFollowsTheHeightProfile) {
    WindSettings settings = WindSettings::strong();
    settings.turbulence.intensity = 0.0f;
    settings.gusts.rate = 0.0f;
    const WindField field = make(settings);
    const glm::vec3 at_reference = field.air_velocity({0, 10, 0}, 3.0, {0, 0, 0});
    EXPECT_NEAR(at_reference.x, settings.mean_speed, 1e-4f);
    EXPECT_NEAR(at_reference.y, 0.0f, 1e-6f);
    const float low = field.air_velocity({0, 2.5f, 0}, 3.0, {0, 0, 0}).x;
    EXPECT_NEAR(low, settings.mean_speed * std::pow(0.25f, settings.shear_exponent), 1e-4f);
    EXPECT_LT(low, at_reference.x);
}

TEST(WindField, TurbulenceHasTheRequestedIntensityAndNoMean) {
    WindSettings settings = WindSettings::strong();
    settings.gusts.rate = 0.0f;
    const WindField field = make(settings);
    // Sampled at one point for a long time: the carried pattern passes by at the mean speed.
    std::vector<double> along, across, up;
    for (int i = 0; i < 40000; ++i) {
        const glm::vec3 v = field.air_velocity({0, 10, 0}, 0.37 * i, {0, 0, 0});
        along.push_back(v.x - settings.mean_speed);
        up.push_back(v.y);
        across.push_back(v.z);
    }
    const double sigma = settings.turbulence.intensity * settings.mean_speed;
    EXPECT_NEAR(standard_deviation(along), sigma, 0.15 * sigma);
    EXPECT_NEAR(standard_deviation(across), settings.turbulence.lateral_ratio * sigma,
                0.15 * settings.turbulence.lateral_ratio * sigma);
    EXPECT_NEAR(standard_deviation(up), settings.turbulence.vertical_ratio * sigma,
                0.15 * settings.turbulence.vertical_ratio * sigma);
    EXPECT_NEAR(mean(along), 0.0, 0.05 * sigma);
}

TEST(WindField, GustsArriveAsOftenAndAsStrongAsSet) {
    WindSettings settings = WindSettings::breeze();
    settings.turbulence.intensity = 0.0f;
    settings.gusts.rate = 0.01f;  // rare enough that they hardly ever overlap
    settings.gusts.strength_spread = 0.0f;
    settings.gusts.duration_spread = 0.0f;
    const WindField field = make(settings);
    const GustSettings& g = settings.gusts;
    // Mean of G over time = rate × strength × (rise/2 + hold + fall/2) × the lateral profile's
    // mean over uniformly placed centres, √π/2.
    const double expected = g.rate * g.strength *
                            (0.5 * g.rise_seconds + g.hold_seconds + 0.5 * g.fall_seconds) *
                            std::sqrt(std::acos(-1.0)) / 2.0;
    double sum = 0.0;
    const int samples = 1000000;
    for (int i = 0; i < samples; ++i)
        sum += field.gust_factor({0, 5, 0}, 1.0 * i);
    EXPECT_NEAR(sum / samples, expected, 0.1 * expected);
}

TEST(WindField, GustsDoNotStackUp) {
    WindSettings settings = WindSettings::storm();
    settings.gusts.rate = 2.0f;  // many overlapping gusts
    const WindField field = make(settings);
    const float ceiling = settings.gusts.strength * (1.0f + settings.gusts.strength_spread);
    float peak = 0.0f;
    for (int i = 0; i < 100000; ++i)
        peak = std::max(peak, field.gust_factor({0, 5, 0}, 0.1 * i));
    EXPECT_LE(peak, ceiling * (1.0f + 1e-6f));
    EXPECT_GT(peak, 0.8f * ceiling);
}

TEST(WindField, GustFrontsTravelDownwindAtTheMeanSpeed) {
    WindSettings settings = WindSettings::strong();
    settings.turbulence.intensity = 0.0f;
    const WindField field = make(settings);
    const float distance = 30.0f;  // metres downwind
    const double travel = double(distance) / double(settings.mean_speed);
    for (int i = 0; i < 2000; ++i) {
        const double t = 0.25 * i;
        EXPECT_NEAR(field.gust_factor({distance, 5, 0}, t + travel),
                    field.gust_factor({0, 5, 0}, t), 1e-5);
    }
    // And gusts do happen on that stretch (the check above is not about zeros).
    double peak = 0.0;
    for (int i = 0; i < 2000; ++i)
        peak = std::max(peak, double(field.gust_factor({0, 5, 0}, 0.25 * i)));
    EXPECT_GT(peak, 0.3 * settings.gusts.strength);
}

TEST(WindField, SameSeedSameBitsOtherSeedOtherWind) {
    const WindField a = make(WindSettings::storm(), 3);
    const WindField b = make(WindSettings::storm(), 3);
    const WindField c = make(WindSettings::storm(), 4);
    int different = 0;
    for (int i = 0; i < 500; ++i) {
        const float x = static_cast<float>(i);
        const glm::vec3 p(0.3f * x, 2.0f, -0.1f * x);
        const glm::vec3 va =
            a.air_velocity(p, 0.11 * i, a.branch_noise_offset(static_cast<std::uint32_t>(i)));
        const glm::vec3 vb =
            b.air_velocity(p, 0.11 * i, b.branch_noise_offset(static_cast<std::uint32_t>(i)));
        const glm::vec3 vc =
            c.air_velocity(p, 0.11 * i, c.branch_noise_offset(static_cast<std::uint32_t>(i)));
        EXPECT_EQ(va, vb);
        different += va != vc;
    }
    EXPECT_GT(different, 490);
}

TEST(WindField, BranchOffsetsDecorrelateNeighbours) {
    WindSettings settings = WindSettings::strong();
    settings.gusts.rate = 0.0f;
    const WindField field = make(settings);
    std::vector<double> a, b;
    for (int i = 0; i < 4000; ++i) {
        a.push_back(field.air_velocity({0, 5, 0}, 0.1 * i, field.branch_noise_offset(1)).z);
        b.push_back(field.air_velocity({0, 5, 0.3f}, 0.1 * i, field.branch_noise_offset(2)).z);
    }
    const double ma = mean(a), mb = mean(b);
    double cov = 0.0;
    for (std::size_t i = 0; i < a.size(); ++i)
        cov += (a[i] - ma) * (b[i] - mb);
    const double correlation =
        cov / static_cast<double>(a.size()) / (standard_deviation(a) * standard_deviation(b));
    EXPECT_LT(correlation, 0.7);
}

TEST(WindField, BadSettingsNameTheField) {
    auto message = [](WindSettings s) {
        Result<WindField> field = WindField::create(s, 1);
        return field ? std::string() : field.error().message;
    };
    WindSettings s = WindSettings::breeze();
    s.mean_speed = -1.0f;
    EXPECT_NE(message(s).find("wind.mean_speed"), std::string::npos);
    s = WindSettings::breeze();
    s.mean_speed = std::nanf("");
    EXPECT_NE(message(s).find("wind.mean_speed"), std::string::npos);
    s = WindSettings::breeze();
    s.gusts.rate = -0.1f;
    EXPECT_NE(message(s).find("wind.gusts.rate"), std::string::npos);
    s = WindSettings::breeze();
    s.gusts.rise_seconds = 0.0f;
    EXPECT_NE(message(s).find("wind.gusts.rise_seconds"), std::string::npos);
    s = WindSettings::breeze();
    s.turbulence.length_scale = 0.0f;
    EXPECT_NE(message(s).find("wind.turbulence.length_scale"), std::string::npos);
    s = WindSettings::breeze();
    s.turbulence.octaves = 9;
    EXPECT_NE(message(s).find("wind.turbulence.octaves"), std::string::npos);
    s = WindSettings::breeze();
    s.direction = {0, 1, 0};
    EXPECT_NE(message(s).find("wind.direction"), std::string::npos);
    s = WindSettings::breeze();
    s.air_density = std::numeric_limits<float>::infinity();
    EXPECT_NE(message(s).find("wind.air_density"), std::string::npos);
}

}  // namespace
}  // namespace treecage
