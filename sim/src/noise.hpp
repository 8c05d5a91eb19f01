#pragma once
// Counter-based randomness and smooth noise for the wind: every value is a pure function of a
// seed and integer coordinates, so the wind needs no state and gives the same bits on every
// thread, every run, every restore.

#include <cmath>
#include <cstdint>

namespace treecage::detail {

/// A 64-bit finaliser (MurmurHash3's fmix64): every input bit changes every output bit.
inline std::uint64_t mix64(std::uint64_t x) {
    x ^= x >> 33;
    x *= 0xff51afd7ed558ccdull;
    x ^= x >> 33;
    x *= 0xc4ceb9fe1a85ec53ull;
    x ^= x >> 33;
    return x;
}

/// Hash of a seed and up to three integers.
inline std::uint64_t hash64(std::uint64_t seed, std::int64_t a, std::int64_t b = 0,
                            std::int64_t c = 0) {
    std::uint64_t h = mix64(seed ^ 0x9e3779b97f4a7c15ull);
    h = mix64(h ^ (static_cast<std::uint64_t>(a) * 0xbf58476d1ce4e5b9ull));
    h = mix64(h ^ (static_cast<std::uint64_t>(b) * 0x94d049bb133111ebull));
    h = mix64(h ^ (static_cast<std::uint64_t>(c) * 0x2545f4914f6cdd1dull));
    return h;
}

/// Uniform double in [0, 1) from a hash (its top 53 bits).
inline double unit_from_hash(std::uint64_t h) {
    return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}

/// The i-th uniform of a stream named by (seed, a, b).
inline double uniform(std::uint64_t seed, std::int64_t a, std::int64_t b, std::int64_t i) {
    return unit_from_hash(hash64(seed, a, b, i));
}

inline double fade(double t) {
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
}

inline double lerp(double a, double b, double t) {
    return a + t * (b - a);
}

/// Hash of a lattice point: one finaliser over the three coordinates mixed with large odd
/// constants (cheap; the noise needs decorrelated corners, not cryptographic quality).
inline std::uint64_t lattice_hash(std::uint64_t seed, std::int64_t i, std::int64_t j,
                                  std::int64_t k) {
    return mix64(seed ^ (static_cast<std::uint64_t>(i) * 0x9e3779b97f4a7c15ull) ^
                 (static_cast<std::uint64_t>(j) * 0xc2b2ae3d27d4eb4full) ^
                 (static_cast<std::uint64_t>(k) * 0x165667b19e3779f9ull));
}

/// The 12 cube-edge gradients of improved Perlin noise, padded to 16 by repeating four of them
/// (Perlin's own trick), so that 4 bits of a hash pick one without a division.
inline constexpr signed char edge_gradients[16][3] = {
    {1, 1, 0}, {-1, 1, 0}, {1, -1, 0}, {-1, -1, 0}, {1, 0, 1}, {-1, 0, 1}, {1, 0, -1}, {-1, 0, -1},
    {0, 1, 1}, {0, -1, 1}, {0, 1, -1}, {0, -1, -1}, {1, 1, 0}, {-1, 1, 0}, {0, -1, 1}, {0, -1, -1}};

inline float fadef(float t) {
    return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f);
}

inline float lerpf(float a, float b, float t) {
    return a + t * (b - a);
}

/// Three independent gradient noises in 3D at once (Perlin's improved noise on a hashed
/// lattice; each corner's one hash picks the three gradients with different bits): smooth (C2),
/// zero at every lattice point, each component in about [−1, 1] with a standard deviation of
/// about 0.27. The lattice cell is found in double (coordinates grow with time), the rest is in
/// float. Writes out[0..2].
inline void gradient_noise3(std::uint64_t seed, double x, double y, double z, float out[3]) {
    const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
    const auto i = static_cast<std::int64_t>(fx);
    const auto j = static_cast<std::int64_t>(fy);
    const auto k = static_cast<std::int64_t>(fz);
    const auto u = static_cast<float>(x - fx), v = static_cast<float>(y - fy),
               w = static_cast<float>(z - fz);
    const float su = fadef(u), sv = fadef(v), sw = fadef(w);
    float corner[3][8];
    for (int c = 0; c < 8; ++c) {
        const int di = c & 1, dj = (c >> 1) & 1, dk = (c >> 2) & 1;
        const std::uint64_t h = lattice_hash(seed, i + di, j + dj, k + dk);
        const float x0 = u - static_cast<float>(di), y0 = v - static_cast<float>(dj),
                    z0 = w - static_cast<float>(dk);
        for (int n = 0; n < 3; ++n) {
            const signed char* g = edge_gradients[(h >> (20 + 8 * n)) & 15];
            corner[n][c] = static_cast<float>(g[0]) * x0 + static_cast<float>(g[1]) * y0 +
                           static_cast<float>(g[2]) * z0;
        }
    }
    for (int n = 0; n < 3; ++n) {
        const float* q = corner[n];
        const float x00 = lerpf(q[0], q[1], su), x10 = lerpf(q[2], q[3], su);
        const float x01 = lerpf(q[4], q[5], su), x11 = lerpf(q[6], q[7], su);
        out[n] = lerpf(lerpf(x00, x10, sv), lerpf(x01, x11, sv), sw);
    }
}

}  // namespace treecage::detail
