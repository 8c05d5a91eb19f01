#include "treecage/sim/wind.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <glm/geometric.hpp>

#include "check.hpp"
#include "noise.hpp"

namespace treecage {
namespace {

// Salts that give each use of the seed its own stream.
constexpr std::int64_t gust_salt = 0x67757374;          // "gust"
constexpr std::int64_t turbulence_salt = 0x7475726200;  // "turb"
constexpr std::int64_t branch_salt = 0x6272616e;        // "bran"

// Standard deviation of one octave of detail::gradient_noise3, measured over 2·10⁶ random points
// (0.2700); the octave sum's is this times sqrt(Σ 4^-o) because the octaves are independent.
constexpr double octave_noise_std = 0.2700;
// Lateral cells are two gust widths wide; five of them reach 4 widths, where a gust's Gaussian
// profile is e^-16 of its peak.
constexpr int lateral_cell_reach = 2;
constexpr int max_gusts_per_cell = 32;

using detail::check_range;
using detail::field_error;

bool finite(float x) {
    return std::isfinite(x);
}

double smoothstep(double t) {
    t = std::clamp(t, 0.0, 1.0);
    return t * t * (3.0 - 2.0 * t);
}

// Number of events of a Poisson process with mean `lambda`, from one uniform (inversion).
// `calm` is e^-λ, the probability of none.
int poisson_count(double lambda, double calm, double u) {
    double p = calm;
    double cumulative = p;
    int k = 0;
    while (u > cumulative && k < max_gusts_per_cell) {
        ++k;
        p *= lambda / k;
        cumulative += p;
    }
    return k;
}

}  // namespace

WindSettings WindSettings::calm() {
    WindSettings s;
    s.mean_speed = 0.0f;
    s.turbulence.intensity = 0.0f;
    s.gusts.rate = 0.0f;
    return s;
}

WindSettings WindSettings::breeze() {
    return WindSettings{};  // the defaults are the breeze
}

WindSettings WindSettings::strong() {
    WindSettings s;
    s.mean_speed = 12.0f;
    s.turbulence.intensity = 0.25f;
    s.turbulence.length_scale = 12.0f;
    s.turbulence.evolution_seconds = 2.0f;
    s.gusts.rate = 0.1f;
    s.gusts.strength = 0.5f;
    s.gusts.rise_seconds = 1.0f;
    s.gusts.hold_seconds = 1.5f;
    s.gusts.fall_seconds = 2.0f;
    s.gusts.width = 40.0f;
    return s;
}

WindSettings WindSettings::storm() {
    WindSettings s;
    s.mean_speed = 24.0f;
    s.turbulence.intensity = 0.3f;
    s.turbulence.length_scale = 16.0f;
    s.turbulence.evolution_seconds = 1.5f;
    s.gusts.rate = 1.0f / 6.0f;
    s.gusts.strength = 0.6f;
    s.gusts.rise_seconds = 0.8f;
    s.gusts.hold_seconds = 1.5f;
    s.gusts.fall_seconds = 2.0f;
    s.gusts.width = 50.0f;
    return s;
}

Status WindSettings::validate(const std::string& where) const {
    if (!finite(direction.x) || !finite(direction.y) || !finite(direction.z))
        return field_error(where, "direction", "is NaN or infinite");
    if (mean_speed > 0.0f && std::hypot(direction.x, direction.z) < 1e-6f)
        return field_error(where, "direction", "has no horizontal part");
    const std::string turbulence_where = where + ".turbulence";
    const std::string gust_where = where + ".gusts";
    const Status checks[] = {
        check_range(where, "mean_speed", mean_speed, 0.0f, 100.0f, false, "m/s"),
        check_range(where, "reference_height", reference_height, 0.0f, 1000.0f, true, "m"),
        check_range(where, "shear_exponent", shear_exponent, 0.0f, 1.0f, false, "(1)"),
        check_range(where, "min_height", min_height, 0.0f, 1000.0f, true, "m"),
        check_range(where, "air_density", air_density, 0.0f, 10.0f, true, "kg/m^3"),
        check_range(turbulence_where, "intensity", turbulence.intensity, 0.0f, 2.0f, false, "(1)"),
        check_range(turbulence_where, "length_scale", turbulence.length_scale, 0.0f, 1e4f, true,
                    "m"),
        check_range(turbulence_where, "evolution_seconds", turbulence.evolution_seconds, 0.0f, 1e4f,
                    true, "s"),
        check_range(turbulence_where, "lateral_ratio", turbulence.lateral_ratio, 0.0f, 2.0f, false,
                    "(1)"),
        check_range(turbulence_where, "vertical_ratio", turbulence.vertical_ratio, 0.0f, 2.0f,
                    false, "(1)"),
        check_range(turbulence_where, "branch_offset", turbulence.branch_offset, 0.0f, 100.0f,
                    false, "(length scales)"),
        check_range(gust_where, "rate", gusts.rate, 0.0f, 10.0f, false, "1/s"),
        check_range(gust_where, "strength", gusts.strength, 0.0f, 5.0f, false, "(1)"),
        check_range(gust_where, "strength_spread", gusts.strength_spread, 0.0f, 0.999f, false,
                    "(1)"),
        check_range(gust_where, "rise_seconds", gusts.rise_seconds, 0.0f, 600.0f, true, "s"),
        check_range(gust_where, "hold_seconds", gusts.hold_seconds, 0.0f, 600.0f, false, "s"),
        check_range(gust_where, "fall_seconds", gusts.fall_seconds, 0.0f, 600.0f, true, "s"),
        check_range(gust_where, "duration_spread", gusts.duration_spread, 0.0f, 0.999f, false,
                    "(1)"),
        check_range(gust_where, "width", gusts.width, 0.0f, 1e5f, true, "m"),
    };
    for (const Status& s : checks)
        if (!s) return s;
    if (turbulence.octaves < 1 || turbulence.octaves > 6)
        return field_error(turbulence_where, "octaves", "= ", turbulence.octaves,
                           " is out of range [1, 6]");
    return ok_status();
}

Result<WindField> WindField::create(const WindSettings& settings, std::uint64_t seed) {
    if (Status s = settings.validate(); !s) return s.error();
    WindField field;
    field.settings_ = settings;
    field.seed_ = seed;
    const glm::vec3 horizontal(settings.direction.x, 0.0f, settings.direction.z);
    const float length = glm::length(horizontal);
    field.along_ = length > 1e-6f ? horizontal / length : glm::vec3(1.0f, 0.0f, 0.0f);
    // Right-handed (along, up, across): across = along × up.
    field.across_ = glm::cross(field.along_, glm::vec3(0.0f, 1.0f, 0.0f));
    const GustSettings& g = settings.gusts;
    field.gust_cell_seconds_ =
        static_cast<double>(g.rise_seconds + g.hold_seconds + g.fall_seconds) *
        (1.0 + static_cast<double>(g.duration_spread));
    field.gust_seed_ = detail::hash64(seed, gust_salt);
    field.gust_cell_calm_ = std::exp(-static_cast<double>(g.rate) * field.gust_cell_seconds_);
    for (int o = 0; o < 6; ++o)
        field.octave_seeds_[static_cast<std::size_t>(o)] = detail::hash64(seed, turbulence_salt, o);
    const float fields[] = {settings.direction.x,
                            settings.direction.y,
                            settings.direction.z,
                            settings.mean_speed,
                            settings.reference_height,
                            settings.shear_exponent,
                            settings.min_height,
                            settings.air_density,
                            settings.turbulence.intensity,
                            settings.turbulence.length_scale,
                            static_cast<float>(settings.turbulence.octaves),
                            settings.turbulence.evolution_seconds,
                            settings.turbulence.lateral_ratio,
                            settings.turbulence.vertical_ratio,
                            settings.turbulence.branch_offset,
                            g.rate,
                            g.strength,
                            g.strength_spread,
                            g.rise_seconds,
                            g.hold_seconds,
                            g.fall_seconds,
                            g.duration_spread,
                            g.width};
    std::uint64_t h = detail::mix64(seed ^ 0x77696e64u);
    for (float f : fields) {
        std::uint32_t bits;
        std::memcpy(&bits, &f, sizeof bits);
        h = detail::mix64(h ^ bits);
    }
    field.fingerprint_ = h;
    return field;
}

float WindField::mean_speed_at(float height) const {
    const float y = std::max(height, settings_.min_height);
    return settings_.mean_speed *
           std::pow(y / settings_.reference_height, settings_.shear_exponent);
}

float WindField::gust_factor(glm::vec3 position, double time) const {
    const GustSettings& g = settings_.gusts;
    if (g.rate <= 0.0f || settings_.mean_speed <= 0.0f) return 0.0f;
    // Gust time ξ: the front that passes the origin's across-wind line at ξ reaches a point
    // (x·along)/U later, so gusts travel downwind at the mean speed.
    const double along = static_cast<double>(glm::dot(position, along_));
    const double across = static_cast<double>(glm::dot(position, across_));
    const double xi = time - along / static_cast<double>(settings_.mean_speed);
    const double cell_seconds = gust_cell_seconds_;
    const double lateral_cell = 2.0 * static_cast<double>(g.width);
    const auto time_cell = static_cast<std::int64_t>(std::floor(xi / cell_seconds));
    const auto lane = static_cast<std::int64_t>(std::floor(across / lateral_cell));
    const double lambda = static_cast<double>(g.rate) * cell_seconds;
    const double width = static_cast<double>(g.width);
    double factor = 0.0;
    for (std::int64_t t = time_cell - 1; t <= time_cell; ++t)
        for (std::int64_t l = lane - lateral_cell_reach; l <= lane + lateral_cell_reach; ++l) {
            // Cell (t, l) of the (ξ, across) plane: its events, each from its own uniforms.
            const std::uint64_t cell_seed = detail::lattice_hash(gust_seed_, t, l, 0);
            const int count =
                poisson_count(lambda, gust_cell_calm_, detail::unit_from_hash(cell_seed));
            for (int e = 0; e < count; ++e) {
                // One hash per gust: four 16-bit uniforms (start, duration, strength, centre).
                const std::uint64_t bits = detail::mix64(
                    cell_seed + 0x9e3779b97f4a7c15ull * static_cast<std::uint64_t>(e + 1));
                auto u = [bits](int k) {
                    return (static_cast<double>((bits >> (16 * k)) & 0xffff) + 0.5) / 65536.0;
                };
                const double start = (static_cast<double>(t) + u(0)) * cell_seconds;
                const double tau = xi - start;
                if (tau <= 0.0) continue;
                const double spread = static_cast<double>(g.duration_spread);
                const double scale = 1.0 + spread * (2.0 * u(1) - 1.0);
                const double rise = static_cast<double>(g.rise_seconds) * scale;
                const double hold = static_cast<double>(g.hold_seconds) * scale;
                const double fall = static_cast<double>(g.fall_seconds) * scale;
                if (tau >= rise + hold + fall) continue;
                const double shape = tau < rise ? smoothstep(tau / rise)
                                     : tau < rise + hold
                                         ? 1.0
                                         : 1.0 - smoothstep((tau - rise - hold) / fall);
                const double strength =
                    static_cast<double>(g.strength) *
                    (1.0 + static_cast<double>(g.strength_spread) * (2.0 * u(2) - 1.0));
                const double centre = (static_cast<double>(l) + u(3)) * lateral_cell;
                const double offset = (across - centre) / width;
                // Gusts do not stack: where two overlap, the stronger one blows.
                factor = std::max(factor, strength * shape * std::exp(-offset * offset));
            }
        }
    return static_cast<float>(factor);
}

glm::vec3 WindField::branch_noise_offset(std::uint32_t branch) const {
    const float reach = settings_.turbulence.branch_offset * settings_.turbulence.length_scale;
    glm::vec3 offset;
    for (int axis = 0; axis < 3; ++axis)
        offset[axis] = reach * static_cast<float>(
                                   2.0 * detail::uniform(seed_, branch_salt, branch, axis) - 1.0);
    return offset;
}

WindProbe WindField::probe(glm::vec3 position, glm::vec3 noise_offset) const {
    return {position, noise_offset, mean_speed_at(position.y)};
}

glm::vec3 WindField::air_velocity(glm::vec3 position, double time, glm::vec3 noise_offset) const {
    return air_velocity(probe(position, noise_offset), time);
}

glm::vec3 WindField::air_velocity(const WindProbe& probe, double time) const {
    if (settings_.mean_speed <= 0.0f) return glm::vec3(0.0f);
    const glm::vec3 position = probe.position;
    const glm::vec3 noise_offset = probe.noise_offset;
    const float mean = probe.mean_speed * (1.0f + gust_factor(position, time));
    glm::vec3 velocity = mean * along_;
    const TurbulenceSettings& turbulence = settings_.turbulence;
    if (turbulence.intensity <= 0.0f) return velocity;

    // Noise coordinates: carried downwind at the mean speed, drifting slowly along a fixed
    // direction of the noise space so that the carried pattern also changes (finer octaves
    // change faster because the drift is scaled with them).
    const double inverse_length = 1.0 / static_cast<double>(turbulence.length_scale);
    const double carried = static_cast<double>(settings_.mean_speed) * time;
    const double drift = time / static_cast<double>(turbulence.evolution_seconds);
    const glm::vec3 p = position + noise_offset;
    const double qx =
        (static_cast<double>(p.x) - carried * static_cast<double>(along_.x)) * inverse_length +
        0.36 * drift;
    const double qy = static_cast<double>(p.y) * inverse_length + 0.48 * drift;
    const double qz =
        (static_cast<double>(p.z) - carried * static_cast<double>(along_.z)) * inverse_length +
        0.80 * drift;
    float component[3] = {0.0f, 0.0f, 0.0f};
    double octave_weights = 0.0;
    double frequency = 1.0;
    float amplitude = 1.0f;
    for (int o = 0; o < turbulence.octaves; ++o, frequency *= 2.0, amplitude *= 0.5f) {
        octave_weights += static_cast<double>(amplitude * amplitude);
        float octave[3];
        detail::gradient_noise3(octave_seeds_[o], qx * frequency, qy * frequency, qz * frequency,
                                octave);
        for (int c = 0; c < 3; ++c)
            component[c] += amplitude * octave[c];
    }
    // Turbulence scales with the mean wind, not with the gusts on top of it (a gust is itself
    // the energetic end of the turbulence; scaling both would count it twice).
    const auto normalise =
        static_cast<float>(static_cast<double>(turbulence.intensity * probe.mean_speed) /
                           (octave_noise_std * std::sqrt(octave_weights)));
    velocity += (component[0] * normalise) * along_ +
                (component[1] * normalise * turbulence.lateral_ratio) * across_ +
                glm::vec3(0.0f, component[2] * normalise * turbulence.vertical_ratio, 0.0f);
    return velocity;
}

}  // namespace treecage
