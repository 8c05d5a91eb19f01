#pragma once
// The per-instance part of the spring simulation: the state (controls d and their velocities)
// and the fixed-step integrator that advances it. Shared immutable data lives in SpringModel.
//
// Integration: a fixed internal step dt = SpringModel::substep() and an accumulator; a frame of
// any length takes as many whole steps as fit and the controls it hands out are interpolated
// between the last two steps, so the motion does not stutter when the frame rate and dt beat.
// Each step is symplectic Euler with the velocity terms (wood damping and the linearised air
// drag) implicit, and the own spring's coefficients matched so that a free vertex oscillates
// with exactly its continuous frequency and decay (docs/simulation.md, "Integration").
//
// Determinism: every quantity of a cage is computed by one thread from the state and the parent
// cage's results, with no reduction across threads, so the bits do not depend on the thread
// count or the scheduling. The wind is a pure function of position and time. No step allocates.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/model/result.hpp"
#include "treecage/sim/spring_model.hpp"
#include "treecage/sim/wind.hpp"

namespace treecage {

/// Per-frame inputs besides the wind (growth uses them; leave them empty otherwise).
struct SpringLoads {
    /// Per cage, a factor on its drag area (a growing branch catches wind in proportion to its
    /// grown size); empty = 1 everywhere.
    std::span<const float> drag_scale;
    /// Per cage, the gravity load across its axis in units of its weight, on top of the rest
    /// pose (which already is the full-grown tree's equilibrium); empty = 0 everywhere.
    std::span<const float> gravity_factor;
    /// Per cage vertex, an external force on top of wind, springs and gravity (e.g. the
    /// collision response), #K×3 [N], held constant over the advance; empty = none. A clamped
    /// base-ring vertex ignores it.
    std::span<const float> external_force;
};

/// Spring state and integrator for one tree. Not thread-safe; run one per tree (they may share
/// a SpringModel and a WindField).
class SpringSimulation {
public:
    /// A simulation at rest at time 0. `model` must outlive it. threads: OpenMP threads for the
    /// per-cage loops; 0 = automatic: one thread below 2048 cages (a step's work per level is then
    /// shorter than the threads' barriers), all available above. Allocates all its memory here.
    explicit SpringSimulation(const SpringModel& model, int threads = 1);

    const SpringModel& model() const { return *model_; }
    /// Simulated time [s]: the time the last advance reached.
    double time() const { return time_; }
    /// Whole internal steps taken since time 0.
    std::uint64_t step_count() const { return step_count_; }
    int threads() const { return threads_; }

    /// Advances to `target_time` (≥ time(), finite): takes every whole step that ends at or before
    /// it. Returns the number of steps taken. Errors (nothing changes): a target in the past, NaN,
    /// a load span of the wrong size. Allocates nothing.
    Result<std::size_t> advance_to(double target_time, const WindField& wind,
                                   const SpringLoads& loads = {});
    /// advance_to(time() + seconds, ...).
    Result<std::size_t> advance(double seconds, const WindField& wind,
                                const SpringLoads& loads = {});

    /// The controls at time(): the state interpolated between the last two steps by the
    /// accumulator. #K×3 floats, allocated by the caller; base rings are exactly zero.
    void write_controls(std::span<float> controls) const;
    /// The state itself (at the last whole step), #K×3 each.
    std::span<const float> controls() const { return controls_; }
    std::span<const float> velocities() const { return velocities_; }

    /// Relative kinetic energy ½·Σ m|ḋ|² plus the elastic energy of the own and structural springs
    /// at the last whole step [J]. Uses the simulation's scratch (not const).
    double energy();

    /// Back to rest at time 0.
    void reset();
    /// Puts the cage vertices at the given controls and velocities (#K×3 each) at the current
    /// time, e.g. a branch pulled aside by a user, then released. Errors (nothing changes):
    /// wrong sizes, non-finite values, a moved base-ring vertex (those are clamped).
    Status set_state(std::span<const float> controls, std::span<const float> velocities);

    /// Appends the state (step count, time, controls, velocities, previous controls, and the
    /// model's fingerprint) to `bytes`. Restoring it continues bit for bit.
    void save_state(std::vector<std::byte>& bytes) const;
    /// Restores a state from save_state(). Errors (nothing changes): wrong size or magic, a
    /// state of another model, non-finite values.
    Status restore_state(std::span<const std::byte> bytes);

private:
    // The four passes of a step, one cage at a time (parents before children where it matters).
    void carry_cage(std::size_t cage);  // absolute displacement, velocity, carried axis
    void force_cage(std::size_t cage, std::uint64_t step, const WindField& wind,
                    const SpringLoads& loads);  // wind, drag, structural springs, gravity
    void gather_subtree_loads(std::size_t cage, float air_density, const SpringLoads& loads);
    void integrate_cage(std::size_t cage);  // parents before children

    const SpringModel* model_;
    int threads_ = 1;
    std::uint64_t step_count_ = 0;
    double time_ = 0.0;
    std::vector<float> controls_;           // d, #K×3
    std::vector<float> velocities_;         // ḋ, #K×3
    std::vector<float> previous_controls_;  // d one step earlier, for interpolation

    // Scratch, sized once.
    std::vector<float> displacement_;  // D = d + M·D_parent, #K×3
    std::vector<float> velocity_;      // absolute velocity V = ḋ + M·V_parent
    std::vector<float> acceleration_;  // absolute acceleration of the step
    std::vector<float> force_;         // drag + structural + gravity per vertex
    std::vector<float> air_damping_;   // linearised drag damping per vertex [1/s]
    std::vector<glm::vec3> axis_;      // per cage, its carried branch axis (of its rest shape)
    std::vector<glm::vec3> own_axis_;  // per cage, its deformed axis (its own bending included)
    std::vector<WindProbe> probes_;    // per cage, where it samples the wind
    std::vector<glm::vec3> air_;       // per cage, the air velocity it feels this step
    // Per cage, its wind samples at the start and end of the current sample interval, and that
    // interval's index (a pure function of the wind and the index: never saved, recomputed).
    std::vector<glm::vec3> air_from_, air_to_;
    std::vector<std::uint64_t> air_interval_;
    std::uint64_t air_fingerprint_ = 0;
    std::vector<glm::vec3> passed_load_;  // per cage, the generalised load of its subtrees
};

}  // namespace treecage
