#pragma once
// Small pieces of the spring model's math, shared by the model and the simulation.

#include <cmath>

namespace treecage::detail {

/// ψ(s) = s²(3 − s)/2: a cantilever's deflection under a tip load at arc fraction s ∈ [0, 1],
/// 1 at the tip. The Rayleigh–Ritz shape of every cage: its stiffness, its modal mass, where its
/// children load it.
inline double cantilever_shape(double s) {
    return 0.5 * s * s * (3.0 - s);
}

/// Coefficients (K, G) of one step of
///     v' = v + dt·(a − K·x − G·v) / (1 + dt·G),    x' = x + dt·v'
/// (symplectic Euler with the damping implicit) that make its free motion exactly the damped
/// oscillator ẍ = −ω²x − 2ζωẋ sampled every dt. The step's matrix has determinant 1/(1 + dt·G)
/// and trace (2 + dt·G − dt²K)/(1 + dt·G); the exact flow's eigenvalues e^{(−ζω ± iω_d)dt} have
/// determinant e^{−2ζω·dt} and trace 2e^{−ζω·dt}cos(ω_d·dt). Equating them gives G and K. For
/// ω·dt → 0 they tend to 2ζω and ω².
struct MatchedOscillator {
    double stiffness = 0.0;  // K [1/s²]
    double damping = 0.0;    // G [1/s]
};

inline MatchedOscillator matched_oscillator(double omega, double zeta, double dt) {
    const double decay = zeta * omega * dt;
    const double h = std::expm1(2.0 * decay);
    const double omega_d = omega * std::sqrt(1.0 - zeta * zeta);
    MatchedOscillator m;
    m.damping = h / dt;
    m.stiffness = (2.0 + h - 2.0 * std::exp(decay) * std::cos(omega_d * dt)) / (dt * dt);
    return m;
}

}  // namespace treecage::detail
