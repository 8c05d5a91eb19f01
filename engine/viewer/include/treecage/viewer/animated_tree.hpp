#pragma once
// A tree that plays: the timeline (rig, binding, springs) driven to any time, with a wind that
// can be changed while it runs and cage edits (the paper's interactive mode) on top. What the
// viewer, `treecage render` and the demos share; no GL here (TreeRenderer draws it).
//
// Wind clips: the springs are stepped here with the current WindField, so changing the wind
// keeps the running state (the branches carry on from where they are). Frame controls are the
// springs' controls plus the edits' controls (the deformer is linear in them). Growth clips
// step the timeline's springs (Timeline::simulate_to, with the growth loads) and make the frame
// here: the same springs + edits controls through the CPU deformer, then the growth maps of the
// edited cages, so edits apply to growth playback as well (an edit moves the full-grown cage;
// the growing branch carries it, scaled by its growth). Changing a growth clip's wind or w
// rebuilds the timeline and re-simulates to the current time.

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/cage_carrier.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/engine/timeline.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// A rigged tree with its simulation and edits. Move-only.
class AnimatedTree {
public:
    /// Builds the timeline for `model` (kept inside). Errors: those of Timeline::create.
    static Result<AnimatedTree> create(TreeModel model, const TimelineSettings& settings);

    AnimatedTree(AnimatedTree&&) noexcept;
    AnimatedTree& operator=(AnimatedTree&&) noexcept;
    ~AnimatedTree();

    /// Simulates to `time` [s] (finite, ≥ 0) and computes the frame. Going back in time
    /// restarts the springs from rest and simulates forward again (cost ∝ time). Allocates
    /// nothing when going forward.
    Status advance_to(double time);
    double time() const;

    /// Replaces the wind (see the file comment). Errors: settings that fail validate().
    Status set_wind(const WindSettings& wind);
    /// Rebuilds the binding for another w ∈ [0, 1] and re-simulates to the current time.
    Status set_global_weight(float w);

    /// The edits, applied in order on top of the simulation (wind clips). Errors: an edit naming
    /// a cage or vertex the rig does not have.
    Status set_edits(std::vector<CageEdit> edits);
    const std::vector<CageEdit>& edits() const { return edits_; }
    /// Moves the vertices of one cage by `delta` [m, world frame, as the cage is shown by
    /// cage_positions()]: merged into the last edit if that one moved the same vertices, else a
    /// new edit. Growth clips: the edit is in the full-grown frame, found by taking what is left
    /// of the move back through the cage's growth map (its linear part) a few times, so the
    /// shown centroid of the vertices moves by `delta` to within 1e-4 of |delta| although the
    /// map moves with the cage. Errors as set_edits (the edits are then unchanged), and a
    /// growth cage whose branch has not grown yet (its map is singular).
    Status drag(std::uint32_t cage, std::span<const std::uint32_t> vertices, glm::vec3 delta);

    /// True for a wind clip: the frame is `controls()` for GPU deformation. False for a growth
    /// clip: the frame is `cpu_positions()` (the growth maps are applied on the CPU).
    bool gpu_deformable() const;
    /// This frame's deformer controls, #K×3 (springs + edits).
    std::span<const float> controls() const { return controls_; }
    /// This frame's absolute cage vertex positions, #K×3 (the rig's flat layout); growth clips:
    /// each cage mapped by its branch's growth map, as the growing tree is drawn.
    std::span<const float> cage_positions() const { return cage_positions_; }
    /// This frame's mesh positions from the CPU deformer (#V×3), computed on first use after a
    /// change (a DeformJob over controls(); growth clips: then the growth maps).
    std::span<const float> cpu_positions();
    /// This frame's mesh normals (#V×3, unit), computed with the positions on first use after a
    /// change (DeformJob's normal path, exact at rest and for rigid motions; growth clips: then
    /// the growth maps' cofactors).
    std::span<const float> cpu_normals();

    const TreeModel& model() const { return *model_; }
    const Timeline& timeline() const { return *timeline_; }
    const TimelineSettings& settings() const { return settings_; }
    /// Vertical extent of the full-grown tree [m].
    float height() const { return height_; }

private:
    // The mean of the shown positions (cage_positions()) of `vertices` of `cage`.
    glm::vec3 shown_centroid(std::uint32_t cage, std::span<const std::uint32_t> vertices) const;
    // A⁻¹·delta for the cage's growth map at this frame; an error while it is singular.
    Result<glm::vec3> unmap_growth(std::uint32_t cage, glm::vec3 delta) const;
    AnimatedTree() = default;
    Status rebuild();
    Status recompute_edit_controls();
    void compute_frame();
    void compute_cpu_frame(bool normals);

    std::unique_ptr<TreeModel> model_;
    TimelineSettings settings_;
    std::unique_ptr<Timeline> timeline_;
    std::unique_ptr<WindField> wind_;
    std::unique_ptr<CageCarrier> carrier_;
    std::vector<CageEdit> edits_;
    std::vector<float> controls_, cage_positions_, positions_, normals_;
    std::vector<float> edit_offsets_, edit_controls_, edit_scratch_;
    // Growth clips: per branch λ and σ, per cage its growth maps, the cages before them.
    std::vector<float> length_fractions_, radius_fractions_;
    std::vector<float> growth_transforms_, growth_normal_transforms_, full_cage_positions_;
    bool positions_current_ = false;
    bool normals_current_ = false;
    float height_ = 0.0f;
};

}  // namespace treecage
