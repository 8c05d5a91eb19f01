#pragma once
// The wind: a mean flow with a height profile, gusts that travel with the wind, and turbulence
// (smooth noise carried by the mean flow). A WindField is a pure function of position, time and
// seed: it holds no state, so a simulation that samples it can be saved, restored and re-run bit
// for bit, and any number of trees can share one field and still see gusts reach them at
// different times. docs/simulation.md has the model and the presets.

#include <array>
#include <cstdint>
#include <string>

#include <glm/vec3.hpp>

#include "treecage/model/result.hpp"

namespace treecage {

/// Gusts: events at random times (a Poisson process) whose speed rises, holds and falls. A gust
/// is a front across the wind that travels with the mean wind, so it reaches the upwind side of
/// a tree first; it is `width` wide across the wind, so a neighbouring tree may miss it. Where
/// gusts overlap the strongest one counts (they do not add up).
struct GustSettings {
    float rate = 0.05f;            ///< mean number of gusts per second [1/s]; 0 = no gusts
    float strength = 0.4f;         ///< peak extra speed as a fraction of the mean speed [1]
    float strength_spread = 0.5f;  ///< ± relative random variation of each gust's strength [0,1)
    float rise_seconds = 1.5f;     ///< time from calm to the peak [s]
    float hold_seconds = 1.5f;     ///< time at the peak [s]
    float fall_seconds = 2.5f;     ///< time from the peak back to calm [s]
    float duration_spread = 0.4f;  ///< ± relative random variation of those three times [0,1)
    float width = 30.0f;           ///< Gaussian half-width of a gust across the wind [m]
};

/// Turbulence: a few octaves of smooth gradient noise per velocity component, carried along by
/// the mean wind (Taylor's frozen turbulence) while it slowly changes.
struct TurbulenceSettings {
    /// Standard deviation of the along-wind fluctuation divided by the local mean speed (without
    /// gusts) [1].
    float intensity = 0.2f;
    float length_scale = 8.0f;       ///< size of the largest eddies (noise lattice spacing) [m]
    int octaves = 3;                 ///< each octave halves the size and the amplitude [1, 6]
    float evolution_seconds = 3.0f;  ///< time over which the carried pattern changes [s]
    float lateral_ratio = 0.75f;     ///< across-wind / along-wind standard deviation [1]
    float vertical_ratio = 0.5f;     ///< vertical / along-wind standard deviation [1]
    /// Each branch samples the noise this many length scales away from its neighbours (a random
    /// per-branch offset), so that siblings do not sway in lockstep [1].
    float branch_offset = 0.5f;
};

/// Everything about the air. Speeds are at `reference_height` (10 m is the meteorological
/// standard, the height of the Beaufort scale's speeds).
struct WindSettings {
    glm::vec3 direction{1.0f, 0.0f, 0.0f};  ///< where the wind blows to; only its horizontal part
    float mean_speed = 3.5f;                ///< mean speed at the reference height [m/s]; 0 = calm
    float reference_height = 10.0f;         ///< [m]
    float shear_exponent = 0.15f;  ///< profile U(y) = mean_speed·(y / reference_height)^α [1]
    float min_height = 0.5f;       ///< the profile is held constant below this height [m]
    float air_density = 1.2f;      ///< ρ of the drag law [kg/m³]
    TurbulenceSettings turbulence;
    GustSettings gusts;

    /// No wind at all (growth clips without wind).
    static WindSettings calm();
    /// Beaufort 3, a gentle breeze: 3.5 m/s, light turbulence, a gust every 20 s.
    static WindSettings breeze();
    /// Beaufort 6, a strong breeze: 12 m/s, a gust every 10 s.
    static WindSettings strong();
    /// Beaufort 10, a storm: 24 m/s, strong turbulence, a gust every 6 s.
    static WindSettings storm();

    /// Checks every field; the message names it (prefixed by `where`, e.g. "wind.gusts.rate").
    Status validate(const std::string& where = "wind") const;
};

/// A point where the wind is sampled again and again (a cage's centre): what does not change
/// with time, precomputed by WindField::probe().
struct WindProbe {
    glm::vec3 position{0.0f};      ///< [m]
    glm::vec3 noise_offset{0.0f};  ///< where the turbulence is sampled, relative to it [m]
    float mean_speed = 0.0f;       ///< mean speed at its height, without gusts [m/s]
};

/// The air velocity everywhere, at every time. Immutable; cheap to copy; thread-safe.
class WindField {
public:
    /// Checks the settings and precomputes the frame of the wind. Errors name the field.
    static Result<WindField> create(const WindSettings& settings, std::uint64_t seed);

    /// Air velocity [m/s] at `position` [m] and `time` [s]. `noise_offset` [m] shifts where the
    /// turbulence is sampled (branch_noise_offset() gives each branch its own). Allocates nothing.
    glm::vec3 air_velocity(glm::vec3 position, double time, glm::vec3 noise_offset) const;
    /// The same at a probe (faster: the height profile is precomputed).
    glm::vec3 air_velocity(const WindProbe& probe, double time) const;
    /// A probe at `position` whose turbulence is sampled `noise_offset` away.
    WindProbe probe(glm::vec3 position, glm::vec3 noise_offset) const;

    /// The gust factor G ≥ 0 at a position and time: the mean speed there is multiplied by 1 + G.
    /// G is the strongest gust present, at most strength·(1 + strength_spread).
    float gust_factor(glm::vec3 position, double time) const;

    /// Mean speed (no gusts, no turbulence) at a height [m/s].
    float mean_speed_at(float height) const;

    /// A random offset of about turbulence.branch_offset length scales, fixed per branch id.
    glm::vec3 branch_noise_offset(std::uint32_t branch) const;

    const WindSettings& settings() const { return settings_; }
    /// Changes with the seed and every setting: two fields with the same fingerprint blow alike
    /// (the simulation keys its cached wind samples on it).
    std::uint64_t fingerprint() const { return fingerprint_; }
    /// Unit horizontal direction the wind blows to (+X when the settings give none).
    glm::vec3 direction() const { return along_; }

private:
    WindField() = default;

    WindSettings settings_;
    std::uint64_t seed_ = 0;
    std::uint64_t fingerprint_ = 0;
    glm::vec3 along_{1.0f, 0.0f, 0.0f};
    glm::vec3 across_{0.0f, 0.0f, 1.0f};
    double gust_cell_seconds_ = 1.0;  // no gust lasts longer than one cell
    double gust_cell_calm_ = 1.0;     // probability that a cell holds no gust
    std::uint64_t gust_seed_ = 0;
    std::array<std::uint64_t, 6> octave_seeds_{};
};

}  // namespace treecage
