#pragma once
// The animation timeline: per frame, the spring simulation steps to the frame's time, its
// controls go through the deformer to mesh positions and normals, and for a growth clip the
// growth maps are applied on top. Timeline plays it live (the viewer); bake_wind_clip() and
// bake_growth_clip() record frames into a BakedClip (the CLI's `treecage wind` / `grow`).

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/engine/baked_clip.hpp"
#include "treecage/engine/collisions.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"
#include "treecage/sim/growth.hpp"
#include "treecage/sim/spring_simulation.hpp"
#include "treecage/sim/wind.hpp"

namespace treecage {

/// Everything a timeline needs besides the tree.
struct TimelineSettings {
    ClipKind kind = ClipKind::wind;
    WindSettings wind = WindSettings::breeze();
    SpringSettings springs;
    GrowthSettings growth;  ///< used by growth timelines only
    /// Cage levels and segments. Wind: depth 3 (trunk, limbs, their sub-branches) is the
    /// default. Growth: the depth is raised to the tree's highest order (every branch needs its
    /// own cage).
    CageRigOptions rig{3, 1, 0.05f};
    float global_weight = 0.2f;  ///< w of the paper's equation (1), in [0, 1]
    std::uint64_t seed = 1;      ///< of the wind (gusts, turbulence)
    int threads = 0;             ///< OpenMP threads everywhere; 0 = all available
    bool normals = true;         ///< compute normals every frame
};

/// Wall time of one frame's stages [s].
struct FrameTimings {
    double sim_seconds = 0.0;
    double deform_seconds = 0.0;
    double growth_seconds = 0.0;
};

/// A rigged, bound, simulated tree that produces one frame at a time. Move-only.
class Timeline {
public:
    /// Builds the rig, the binding, the spring model, the simulation at rest at t = 0 and, for
    /// growth, the schedule, and computes the frame at t = 0. Errors name the setting or say
    /// what in the tree is wrong.
    static Result<Timeline> create(const TreeModel& model, const TimelineSettings& settings);

    Timeline(Timeline&&) noexcept;
    Timeline& operator=(Timeline&&) noexcept;
    ~Timeline();

    /// Steps the simulation to `time` (≥ time(), finite) and computes that frame's controls,
    /// cage positions, mesh positions and normals. Allocates nothing.
    Status advance_to(double time);
    /// Steps the simulation only (no frame output), e.g. a warm-up. Allocates nothing.
    Status simulate_to(double time);
    /// An external force on the cage vertices for the following steps (#K×3 [N], e.g. the
    /// collision response), held until set again; empty = none. Errors: a wrong size, a
    /// non-finite value. Allocates only the first time.
    Status set_external_force(std::span<const float> force);
    /// Recomputes the current frame (controls, cage positions, mesh positions and normals)
    /// from the simulation's state, e.g. after simulation().set_state() moved it. Allocates
    /// nothing.
    Status recompute_frame() { return compute_frame(); }
    /// The time the last advance_to() / simulate_to() reached [s] (0 after create()).
    double time() const;

    std::span<const float> positions() const { return positions_; }            ///< #V×3
    std::span<const float> normals() const { return normals_; }                ///< #V×3 or empty
    std::span<const float> controls() const { return controls_; }              ///< #K×3
    std::span<const float> cage_positions() const { return cage_positions_; }  ///< #K×3

    const TimelineSettings& settings() const { return settings_; }
    const CageRig& rig() const { return rig_; }
    const Binding& binding() const { return *binding_; }
    /// Hands the binding over; the timeline must not be used afterwards (for a bake that is
    /// done with it).
    std::unique_ptr<Binding> release_binding() { return std::move(binding_); }
    const SpringModel& spring_model() const { return *spring_model_; }
    SpringSimulation& simulation() { return *simulation_; }
    const WindField& wind() const { return *wind_; }
    /// The growth schedule, or null for a wind timeline.
    const GrowthSchedule* growth() const { return growth_.get(); }
    const FrameTimings& last_frame_timings() const { return last_timings_; }
    double setup_seconds() const { return setup_seconds_; }

private:
    Timeline() = default;
    Status compute_frame();
    void growth_loads(double time);

    TimelineSettings settings_;
    CageRig rig_;
    std::unique_ptr<Binding> binding_;
    std::unique_ptr<SpringModel> spring_model_;
    std::unique_ptr<SpringSimulation> simulation_;
    std::unique_ptr<WindField> wind_;
    std::unique_ptr<GrowthSchedule> growth_;
    std::vector<float> positions_, normals_, controls_, cage_positions_;
    // Growth scratch: per branch λ and σ; per cage drag, gravity, maps.
    std::vector<float> length_fractions_, radius_fractions_, drag_scale_, gravity_factor_;
    std::vector<float> growth_transforms_, growth_normal_transforms_;
    FrameTimings last_timings_;
    double setup_seconds_ = 0.0;
    std::vector<float> external_force_;  // #K×3 or empty (set_external_force)
};

/// Called after every baked frame (the CLI draws a progress bar with it).
struct BakeProgress {
    std::uint64_t frames_done = 0;
    std::uint64_t frame_count = 0;
    double elapsed_seconds = 0.0;
};
using BakeProgressCallback = std::function<void(const BakeProgress&)>;

/// A clip of the full tree in the wind.
struct WindClipSettings {
    double duration_seconds = 10.0;  ///< (0, 86400]; frames = round(duration × fps) ≥ 1
    double fps = 30.0;               ///< (0, 1000]
    /// Simulated before frame 0 so that the clip starts in motion, not at rest [s], [0, 3600].
    double warmup_seconds = 3.0;
    WindSettings wind = WindSettings::breeze();
    SpringSettings springs;
    CageRigOptions rig{3, 1, 0.05f};
    float global_weight = 0.2f;
    std::uint64_t seed = 1;
    int threads = 0;
    bool normals = true;
    /// The largest clip (in bytes of arrays) a bake may allocate; larger requests are an error,
    /// and so is a clip larger than half the machine's physical memory.
    std::uint64_t max_clip_bytes = std::uint64_t{4} << 30;
    /// Collision check (and optional response) on every frame; see bake_wind_clip().
    CollisionSettings collisions;
};

/// A clip from the seedling to the full tree, with wind over it if you like.
struct GrowthClipSettings {
    GrowthSettings growth;        ///< growth.growth_seconds is the growing part of the clip
    double settle_seconds = 2.0;  ///< after the tree is full grown [s], [0, 3600]
    double fps = 30.0;            ///< (0, 1000]; frames at 0, 1/fps, … through the end
    WindSettings wind = WindSettings::calm();
    SpringSettings springs;
    int segments = 1;  ///< cage segments; the depth is the tree's highest order
    float global_weight = 0.2f;
    std::uint64_t seed = 1;
    int threads = 0;
    bool normals = true;
    std::uint64_t max_clip_bytes = std::uint64_t{4} << 30;
};

/// Bakes a wind clip: frame f at warmup + f/fps. Errors name the parameter (fps ≤ 0, NaN,
/// durations over 24 h, a clip larger than max_clip_bytes, bad wind or spring settings) or say
/// what in the tree is wrong. `progress` may be empty. With settings.collisions.enabled every
/// frame is checked (CollisionDetector) and, if `collisions` is not null, the clip's report is
/// written there; with collisions.response the contacts push back on the next frames' steps.
/// If `binding` is not null it receives the binding the clip was deformed with (the clip's
/// positions are rest + W·controls with its weights W; the glTF cage encoding needs it), so
/// that nobody builds it twice.
Result<BakedClip> bake_wind_clip(const TreeModel& model, const WindClipSettings& settings,
                                 const BakeProgressCallback& progress = {},
                                 CollisionReport* collisions = nullptr,
                                 std::unique_ptr<Binding>* binding = nullptr);

/// Bakes a growth clip: frame f at f/fps, from the trunk stub at t = 0 to the full tree at
/// growth_seconds and on to growth_seconds + settle_seconds (the last frame). Errors as
/// bake_wind_clip().
Result<BakedClip> bake_growth_clip(const TreeModel& model, const GrowthClipSettings& settings,
                                   const BakeProgressCallback& progress = {});

/// The binding bake_wind_clip() deforms with, rebuilt from the same settings (rig, global
/// weight, threads): the clip's positions are rest + W·controls with this binding's weights W.
/// The glTF export's cage encoding uses it. Errors as bake_wind_clip()'s set-up.
Result<Binding> build_wind_clip_binding(const TreeModel& model, const WindClipSettings& settings);

}  // namespace treecage
