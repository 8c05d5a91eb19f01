#include "treecage/viewer/animated_tree.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include <glm/geometric.hpp>

#include "treecage/deform/deform_job.hpp"
#include "treecage/sim/growth.hpp"

namespace treecage {

AnimatedTree::AnimatedTree(AnimatedTree&&) noexcept = default;
AnimatedTree& AnimatedTree::operator=(AnimatedTree&&) noexcept = default;
AnimatedTree::~AnimatedTree() = default;

Result<AnimatedTree> AnimatedTree::create(TreeModel model, const TimelineSettings& settings) {
    AnimatedTree tree;
    tree.model_ = std::make_unique<TreeModel>(std::move(model));
    tree.settings_ = settings;
    tree.height_ = tree_height(*tree.model_);
    if (Status built = tree.rebuild(); !built) return built.error();
    return tree;
}

Status AnimatedTree::rebuild() {
    const double resume_time = timeline_ ? timeline_->time() : 0.0;
    Result<Timeline> timeline = Timeline::create(*model_, settings_);
    if (!timeline) return timeline.error();
    Result<WindField> wind = WindField::create(settings_.wind, settings_.seed);
    if (!wind) return wind.error();
    timeline_ = std::make_unique<Timeline>(std::move(timeline).value());
    wind_ = std::make_unique<WindField>(std::move(wind).value());
    Result<CageCarrier> carrier = CageCarrier::build(timeline_->rig(), timeline_->binding());
    if (!carrier) return carrier.error();
    carrier_ = std::make_unique<CageCarrier>(std::move(carrier).value());
    const std::size_t k3 = 3 * timeline_->binding().control_count();
    controls_.assign(k3, 0.0f);
    cage_positions_.assign(k3, 0.0f);
    edit_offsets_.assign(k3, 0.0f);
    edit_controls_.assign(k3, 0.0f);
    edit_scratch_.assign(k3, 0.0f);
    positions_.assign(3 * model_->mesh.vertex_count(), 0.0f);
    normals_.assign(3 * model_->mesh.vertex_count(), 0.0f);
    if (const GrowthSchedule* growth = timeline_->growth()) {
        length_fractions_.assign(growth->branch_count(), 0.0f);
        radius_fractions_.assign(growth->branch_count(), 0.0f);
        growth_transforms_.assign(growth->cage_count() * growth_transform_floats, 0.0f);
        growth_normal_transforms_.assign(growth->cage_count() * growth_normal_floats, 0.0f);
        full_cage_positions_.assign(k3, 0.0f);
    }
    if (Status edited = recompute_edit_controls(); !edited) return edited;
    if (resume_time > 0.0) return advance_to(resume_time);
    compute_frame();
    return ok_status();
}

bool AnimatedTree::gpu_deformable() const {
    return settings_.kind == ClipKind::wind;
}

double AnimatedTree::time() const {
    return timeline_->time();
}

Status AnimatedTree::advance_to(double time) {
    if (!std::isfinite(time) || time < 0.0)
        return Error{"time " + std::to_string(time) + " s must be finite and ≥ 0"};
    if (time < timeline_->time()) timeline_->simulation().reset();
    if (gpu_deformable()) {
        Result<std::size_t> steps = timeline_->simulation().advance_to(time, *wind_);
        if (!steps) return steps.error();
    } else if (Status simulated = timeline_->simulate_to(time); !simulated) {
        return simulated;  // the springs with the growth loads; the frame is made below
    }
    compute_frame();
    return ok_status();
}

void AnimatedTree::compute_frame() {
    timeline_->simulation().write_controls(controls_);
    for (std::size_t i = 0; i < controls_.size(); ++i)
        controls_[i] += edit_controls_[i];
    positions_current_ = normals_current_ = false;
    const GrowthSchedule* growth = gpu_deformable() ? nullptr : timeline_->growth();
    if (growth == nullptr) {
        cage_positions_from_controls(timeline_->binding(), controls_, cage_positions_);
        return;
    }
    // Growth: the edited full-grown cages, their growth maps at this time, and the cages as the
    // growing tree shows them (each mapped by its own branch's map).
    cage_positions_from_controls(timeline_->binding(), controls_, full_cage_positions_);
    growth->evaluate(timeline_->time(), length_fractions_, radius_fractions_, {});
    growth->cage_transforms(length_fractions_, radius_fractions_, full_cage_positions_,
                            growth_transforms_, growth_normal_transforms_);
    const CageRig& rig = timeline_->rig();
    for (std::size_t c = 0; c < rig.cages.size(); ++c) {
        const float* a = growth_transforms_.data() + c * growth_transform_floats;
        for (std::uint32_t k = 0; k < rig.cages[c].vertex_count; ++k) {
            const std::size_t i = 3 * rig.vertex_index(c, k);
            const float x = full_cage_positions_[i], y = full_cage_positions_[i + 1],
                        z = full_cage_positions_[i + 2];
            for (std::size_t r = 0; r < 3; ++r)
                cage_positions_[i + r] =
                    a[4 * r] * x + a[4 * r + 1] * y + a[4 * r + 2] * z + a[4 * r + 3];
        }
    }
}

void AnimatedTree::compute_cpu_frame(bool normals) {
    DeformJob job;
    job.binding = &timeline_->binding();
    job.controls = controls_;
    job.positions = positions_;
    if (normals) job.normals = normals_;
    job.threads = settings_.threads;
    // The jobs were checked by construction (sizes from the binding and the schedule, finite
    // controls from the simulation); a failure would leave the previous frame's output.
    (void)job.Run();
    if (const GrowthSchedule* growth = timeline_->growth(); growth && !gpu_deformable()) {
        GrowthJob grow;
        grow.positions_in = positions_;
        grow.positions_out = positions_;
        if (normals) {
            grow.normals_in = normals_;
            grow.normals_out = normals_;
            grow.cage_normal_transforms = growth_normal_transforms_;
        }
        grow.vertex_cages = growth->vertex_cages();
        grow.cage_transforms = growth_transforms_;
        grow.threads = settings_.threads;
        (void)grow.Run();
    }
    positions_current_ = true;
    normals_current_ = normals;
}

std::span<const float> AnimatedTree::cpu_positions() {
    if (!positions_current_) compute_cpu_frame(false);
    return positions_;
}

std::span<const float> AnimatedTree::cpu_normals() {
    if (!normals_current_) compute_cpu_frame(true);
    return normals_;
}

Status AnimatedTree::set_wind(const WindSettings& wind) {
    if (Status valid = wind.validate(); !valid) return valid;
    Result<WindField> field = WindField::create(wind, settings_.seed);
    if (!field) return field.error();
    settings_.wind = wind;
    if (gpu_deformable()) {
        *wind_ = std::move(field).value();
        return ok_status();
    }
    return rebuild();
}

Status AnimatedTree::set_global_weight(float w) {
    if (!(w >= 0.0f && w <= 1.0f)) return Error{"w = " + std::to_string(w) + " is outside [0, 1]"};
    settings_.global_weight = w;
    return rebuild();
}

Status AnimatedTree::set_edits(std::vector<CageEdit> edits) {
    const CageRig& rig = timeline_->rig();
    for (std::size_t e = 0; e < edits.size(); ++e) {
        const CageEdit& edit = edits[e];
        if (edit.cage >= rig.cages.size())
            return Error{"edit " + std::to_string(e) + ": cage " + std::to_string(edit.cage) +
                         " does not exist (the rig has " + std::to_string(rig.cages.size()) + ")"};
        if (edit.vertices.empty()) return Error{"edit " + std::to_string(e) + ": no vertices"};
        for (std::uint32_t v : edit.vertices)
            if (v >= rig.cages[edit.cage].vertex_count)
                return Error{"edit " + std::to_string(e) + ": cage " + std::to_string(edit.cage) +
                             " has no vertex " + std::to_string(v)};
        if (!std::isfinite(edit.value.x) || !std::isfinite(edit.value.y) ||
            !std::isfinite(edit.value.z))
            return Error{"edit " + std::to_string(e) + ": value is not finite"};
    }
    edits_ = std::move(edits);
    if (Status computed = recompute_edit_controls(); !computed) return computed;
    compute_frame();
    return ok_status();
}

namespace {

/// `edits` with `value` added to the drag of `vertices` of `cage`: merged into the last edit when
/// that one offsets the same vertices, else appended as a new offset edit.
std::vector<CageEdit> with_drag(std::vector<CageEdit> edits, std::uint32_t cage,
                                std::span<const std::uint32_t> vertices, glm::vec3 value) {
    const bool same = !edits.empty() && edits.back().cage == cage &&
                      edits.back().kind == CageEdit::Kind::offset &&
                      std::equal(edits.back().vertices.begin(), edits.back().vertices.end(),
                                 vertices.begin(), vertices.end());
    if (same) {
        edits.back().value += value;
    } else {
        CageEdit edit;
        edit.cage = cage;
        edit.vertices.assign(vertices.begin(), vertices.end());
        edit.kind = CageEdit::Kind::offset;
        edit.value = value;
        edits.push_back(std::move(edit));
    }
    return edits;
}

}  // namespace

glm::vec3 AnimatedTree::shown_centroid(std::uint32_t cage,
                                       std::span<const std::uint32_t> vertices) const {
    const CageRig& rig = timeline_->rig();
    glm::dvec3 sum(0.0);
    for (std::uint32_t v : vertices) {
        const float* p = cage_positions_.data() + 3 * rig.vertex_index(cage, v);
        sum += glm::dvec3(p[0], p[1], p[2]);
    }
    return glm::vec3(sum / static_cast<double>(vertices.size()));
}

Result<glm::vec3> AnimatedTree::unmap_growth(std::uint32_t cage, glm::vec3 delta) const {
    // The shown cage is the full-grown one through x' = A·x + b: A⁻¹·delta, by cofactors.
    const float* a = growth_transforms_.data() + cage * growth_transform_floats;
    const glm::vec3 r0(a[0], a[1], a[2]), r1(a[4], a[5], a[6]), r2(a[8], a[9], a[10]);
    const glm::vec3 c0 = glm::cross(r1, r2), c1 = glm::cross(r2, r0), c2 = glm::cross(r0, r1);
    const float det = glm::dot(r0, c0);
    const float scale = glm::length(r0) * glm::length(r1) * glm::length(r2);
    if (!(std::abs(det) > 1e-6f * scale) || !std::isfinite(det))
        return Error{"cage " + std::to_string(cage) +
                     ": its branch has not grown yet; drag it later in the growth"};
    return (delta.x * c0 + delta.y * c1 + delta.z * c2) / det;
}

Status AnimatedTree::drag(std::uint32_t cage, std::span<const std::uint32_t> vertices,
                          glm::vec3 delta) {
    const bool growing = !gpu_deformable() && timeline_->growth() != nullptr &&
                         cage < timeline_->growth()->cage_count();
    if (!growing || vertices.empty()) return set_edits(with_drag(edits_, cage, vertices, delta));

    // Growth: the map x' = A·x + b itself depends on the cage (its base and axis move with it),
    // so A⁻¹·delta alone leaves the shown vertices off by the change of the map. Each step adds
    // A⁻¹ of what is left, at the map of the cage as last moved, until the shown centroid has
    // moved by delta to within 1e-4 of |delta| (the map changes slowly: two or three steps).
    // The best step is kept; an error leaves the edits as they were.
    const std::vector<CageEdit> before = edits_;
    const glm::vec3 target = shown_centroid(cage, vertices) + delta;
    glm::vec3 full(0.0f), best_full(0.0f), left = delta;
    float best_left = std::numeric_limits<float>::infinity();
    for (int step = 0; step < 8; ++step) {
        Result<glm::vec3> change = unmap_growth(cage, left);
        if (!change) {
            if (step == 0) return change.error();
            break;  // the cage collapsed under a step: keep the best one
        }
        full += *change;
        if (Status s = set_edits(with_drag(before, cage, vertices, full)); !s) {
            (void)set_edits(before);
            return s;
        }
        left = target - shown_centroid(cage, vertices);
        const float length = glm::length(left);
        if (length < best_left) {
            best_left = length;
            best_full = full;
        }
        if (!(length > 1e-4f * glm::length(delta))) return ok_status();
    }
    return set_edits(with_drag(before, cage, vertices, best_full));
}

Status AnimatedTree::recompute_edit_controls() {
    std::fill(edit_offsets_.begin(), edit_offsets_.end(), 0.0f);
    std::fill(edit_controls_.begin(), edit_controls_.end(), 0.0f);
    if (edits_.empty()) return ok_status();
    apply_cage_edits(edits_, *carrier_, edit_offsets_);
    carrier_->controls(edit_offsets_, edit_scratch_, edit_controls_);
    return ok_status();
}

}  // namespace treecage
