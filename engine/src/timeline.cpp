#include "treecage/engine/timeline.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>

#include "treecage/deform/deform_job.hpp"

#if defined(__linux__) || defined(__APPLE__)
#include <unistd.h>
#endif
#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace treecage {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
    return std::chrono::duration<double>(Clock::now() - start).count();
}

template <class... Parts>
Error error(const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    return Error{out.str()};
}

constexpr double max_duration_seconds = 86400.0;  // 24 h
constexpr double max_fps = 1000.0;
constexpr std::uint64_t max_frames = 100'000'000;

Status check_fps(const char* where, double fps) {
    if (!std::isfinite(fps) || fps <= 0.0 || fps > max_fps)
        return error(where, ".fps = ", fps, " is out of range (0, 1000] frames/s");
    return ok_status();
}

Status check_seconds(const char* where, const char* field, double seconds, double lo, double hi,
                     bool open_low) {
    if (!std::isfinite(seconds) || (open_low ? seconds <= lo : seconds < lo) || seconds > hi)
        return error(where, ".", field, " = ", seconds, " s is out of range ", open_low ? "(" : "[",
                     lo, ", ", hi, "] s");
    return ok_status();
}

std::string human_bytes(std::uint64_t bytes) {
    std::ostringstream out;
    out.precision(3);
    if (bytes == std::numeric_limits<std::uint64_t>::max()) return "more than 16 EiB";
    const double b = static_cast<double>(bytes);
    if (b >= 1024.0 * 1024.0 * 1024.0)
        out << b / (1024.0 * 1024.0 * 1024.0) << " GiB";
    else
        out << b / (1024.0 * 1024.0) << " MiB";
    return out.str();
}

// Physical memory, or 0 where the system does not say.
std::uint64_t physical_memory_bytes() {
#if defined(__linux__) || defined(__APPLE__)
    const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
    if (pages > 0 && page > 0)
        return static_cast<std::uint64_t>(pages) * static_cast<std::uint64_t>(page);
#endif
    return 0;
}

Status check_clip_size(const char* where, std::uint64_t frames, std::uint64_t vertices,
                       std::uint64_t controls, bool normals, std::uint64_t max_bytes) {
    if (frames > max_frames)
        return error(where, ": ", frames, " frames is more than the ", max_frames,
                     " a clip may hold (lower fps or the duration)");
    const std::uint64_t bytes = baked_clip_bytes(frames, vertices, controls, normals);
    if (bytes > max_bytes)
        return error(where, ": ", frames, " frames of ", vertices, " vertices need ",
                     human_bytes(bytes), ", more than ", where,
                     ".max_clip_bytes = ", human_bytes(max_bytes),
                     " (lower the fps, the duration or the detail)");
    const std::uint64_t physical = physical_memory_bytes();
    if (physical > 0 && bytes > physical / 2)
        return error(where, ": ", frames, " frames of ", vertices, " vertices need ",
                     human_bytes(bytes), ", more than half of this machine's ",
                     human_bytes(physical), " of physical memory");
    return ok_status();
}

int highest_order(const TreeModel& model) {
    int order = 1;
    for (const Branch& branch : model.branches)
        order = std::max(order, branch.order);
    return order;
}

// Asks the kernel to back a large reserved buffer with huge pages: a clip is hundreds of
// megabytes written once, and faulting it in 4 KiB pages costs more than baking it (measured:
// 1.5 s of page faults for a 10 s clip of the default tree on a virtual machine). Only a hint;
// it changes nothing but speed.
void prefer_huge_pages(std::vector<float>& buffer) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    constexpr std::uintptr_t huge = std::uintptr_t{2} << 20;
    const auto begin = reinterpret_cast<std::uintptr_t>(buffer.data());
    const std::uintptr_t end = begin + buffer.capacity() * sizeof(float);
    const std::uintptr_t first = (begin + huge - 1) / huge * huge, last = end / huge * huge;
    if (last > first) ::madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
#else
    (void)buffer;
#endif
}

// Records frames of a timeline into a clip; shared by both bakes.
Result<BakedClip> record(Timeline& timeline, ClipKind kind, double fps, double start,
                         std::uint64_t frames, const BakeProgressCallback& progress,
                         Clock::time_point started,
                         const std::function<Status(std::uint64_t, double)>& after_frame = {}) {
    BakedClip clip;
    clip.kind = kind;
    clip.fps = fps;
    clip.start_time = start;
    clip.frame_count = frames;
    clip.vertex_count = timeline.positions().size() / 3;
    clip.control_count = timeline.controls().size() / 3;
    const std::size_t mesh = 3 * clip.vertex_count, cage = 3 * clip.control_count;
    // Reserved, then appended frame by frame: each byte is written once (a resize would first
    // zero the whole clip, hundreds of megabytes).
    clip.positions.reserve(frames * mesh);
    if (!timeline.normals().empty()) clip.normals.reserve(frames * mesh);
    clip.controls.reserve(frames * cage);
    clip.cage_positions.reserve(frames * cage);
    prefer_huge_pages(clip.positions);
    prefer_huge_pages(clip.normals);
    clip.timings.setup_seconds = timeline.setup_seconds();
    clip.timings.sim_seconds = timeline.last_frame_timings().sim_seconds;  // the warm-up
    for (std::uint64_t f = 0; f < frames; ++f) {
        const double time = start + static_cast<double>(f) / fps;
        if (Status s = timeline.advance_to(time); !s) return s.error();
        if (after_frame)
            if (Status s = after_frame(f, time); !s) return s.error();
        const FrameTimings& t = timeline.last_frame_timings();
        clip.timings.sim_seconds += t.sim_seconds;
        clip.timings.deform_seconds += t.deform_seconds;
        clip.timings.growth_seconds += t.growth_seconds;
        clip.positions.insert(clip.positions.end(), timeline.positions().begin(),
                              timeline.positions().end());
        clip.normals.insert(clip.normals.end(), timeline.normals().begin(),
                            timeline.normals().end());
        clip.controls.insert(clip.controls.end(), timeline.controls().begin(),
                             timeline.controls().end());
        clip.cage_positions.insert(clip.cage_positions.end(), timeline.cage_positions().begin(),
                                   timeline.cage_positions().end());
        if (progress) progress({f + 1, frames, seconds_since(started)});
    }
    clip.timings.total_seconds = seconds_since(started);
    return clip;
}

}  // namespace

Timeline::Timeline(Timeline&&) noexcept = default;
Timeline& Timeline::operator=(Timeline&&) noexcept = default;
Timeline::~Timeline() = default;

Result<Timeline> Timeline::create(const TreeModel& model, const TimelineSettings& settings) {
    const Clock::time_point started = Clock::now();
    if (Status s = settings.wind.validate("wind"); !s) return s.error();
    if (Status s = settings.springs.validate("springs"); !s) return s.error();
    if (settings.kind != ClipKind::wind && settings.kind != ClipKind::growth)
        return error("timeline: unknown kind ", static_cast<std::uint32_t>(settings.kind));
    if (settings.kind == ClipKind::growth)
        if (Status s = settings.growth.validate("growth"); !s) return s.error();
    if (!std::isfinite(settings.global_weight) || settings.global_weight < 0.0f ||
        settings.global_weight > 1.0f)
        return error("global_weight = ", settings.global_weight, " is out of range [0, 1]");
    if (settings.threads < 0)
        return error("threads = ", settings.threads, " must be 0 (all) or positive");

    Timeline timeline;
    timeline.settings_ = settings;
    CageRigOptions rig_options = settings.rig;
    if (settings.kind == ClipKind::growth) rig_options.depth = std::min(highest_order(model), 16);
    Result<CageRig> rig = build_cage_rig(model, rig_options);
    if (!rig) return rig.error();
    timeline.rig_ = std::move(*rig);
    timeline.settings_.rig = rig_options;
    BindOptions bind;
    bind.global_weight = settings.global_weight;
    bind.threads = settings.threads;
    Result<Binding> binding = build_binding(model.mesh, timeline.rig_, bind);
    if (!binding) return binding.error();
    timeline.binding_ = std::make_unique<Binding>(std::move(*binding));
    Result<SpringModel> springs =
        SpringModel::build(model, timeline.rig_, *timeline.binding_, settings.springs);
    if (!springs) return springs.error();
    timeline.spring_model_ = std::make_unique<SpringModel>(std::move(*springs));
    // Small rigs step faster on one thread than through the threads' barriers.
    const int sim_threads = timeline.spring_model_->cage_count() < 2048 ? 1 : settings.threads;
    timeline.simulation_ = std::make_unique<SpringSimulation>(*timeline.spring_model_, sim_threads);
    Result<WindField> wind = WindField::create(settings.wind, settings.seed);
    if (!wind) return wind.error();
    timeline.wind_ = std::make_unique<WindField>(std::move(*wind));
    if (settings.kind == ClipKind::growth) {
        Result<GrowthSchedule> growth =
            GrowthSchedule::build(model, timeline.rig_, settings.growth);
        if (!growth) return growth.error();
        timeline.growth_ = std::make_unique<GrowthSchedule>(std::move(*growth));
        const std::size_t branches = model.branches.size(), cages = timeline.rig_.cages.size();
        timeline.length_fractions_.assign(branches, 0.0f);
        timeline.radius_fractions_.assign(branches, 0.0f);
        timeline.drag_scale_.assign(cages, 0.0f);
        timeline.gravity_factor_.assign(cages, 0.0f);
        timeline.growth_transforms_.assign(cages * growth_transform_floats, 0.0f);
        timeline.growth_normal_transforms_.assign(cages * growth_normal_floats, 0.0f);
    }
    const std::size_t vertices = model.mesh.vertex_count();
    const std::size_t controls = timeline.binding_->control_count();
    timeline.positions_.assign(3 * vertices, 0.0f);
    if (settings.normals) timeline.normals_.assign(3 * vertices, 0.0f);
    timeline.controls_.assign(3 * controls, 0.0f);
    timeline.cage_positions_.assign(3 * controls, 0.0f);
    timeline.growth_loads(0.0);
    if (Status s = timeline.compute_frame(); !s) return s.error();
    timeline.setup_seconds_ = seconds_since(started);
    return timeline;
}

double Timeline::time() const {
    return simulation_->time();
}

void Timeline::growth_loads(double time) {
    if (!growth_) return;
    growth_->evaluate(time, length_fractions_, radius_fractions_, {});
    growth_->cage_loads(length_fractions_, radius_fractions_, drag_scale_, gravity_factor_);
}

Status Timeline::simulate_to(double time) {
    const Clock::time_point started = Clock::now();
    growth_loads(time);
    SpringLoads loads;
    if (growth_) loads = {drag_scale_, gravity_factor_, {}};
    loads.external_force = external_force_;
    Result<std::size_t> steps = simulation_->advance_to(time, *wind_, loads);
    last_timings_ = {};
    last_timings_.sim_seconds = seconds_since(started);
    if (!steps) return steps.error();
    return ok_status();
}

Status Timeline::set_external_force(std::span<const float> force) {
    if (force.empty()) {
        external_force_.clear();
        return ok_status();
    }
    if (force.size() != controls_.size())
        return error("timeline: ", force.size(), " external force floats for ",
                     controls_.size() / 3, " cage vertices");
    for (std::size_t i = 0; i < force.size(); ++i)
        if (!std::isfinite(force[i]))
            return error("timeline: external force on cage vertex ", i / 3, " is not finite");
    external_force_.assign(force.begin(), force.end());
    return ok_status();
}

Status Timeline::advance_to(double time) {
    if (Status s = simulate_to(time); !s) return s;
    return compute_frame();
}

Status Timeline::compute_frame() {
    Clock::time_point started = Clock::now();
    simulation_->write_controls(controls_);
    cage_positions_from_controls(*binding_, controls_, cage_positions_);
    DeformJob job;
    job.binding = binding_.get();
    job.controls = controls_;
    job.positions = positions_;
    job.normals = normals_;
    job.threads = settings_.threads;
    if (Status s = job.Run(); !s) return s;
    last_timings_.deform_seconds = seconds_since(started);
    if (!growth_) return ok_status();

    started = Clock::now();
    growth_->cage_transforms(length_fractions_, radius_fractions_, cage_positions_,
                             growth_transforms_, growth_normal_transforms_);
    GrowthJob grow;
    grow.positions_in = positions_;
    grow.normals_in = normals_;
    grow.vertex_cages = growth_->vertex_cages();
    grow.cage_transforms = growth_transforms_;
    grow.cage_normal_transforms = growth_normal_transforms_;
    grow.positions_out = positions_;
    grow.normals_out = normals_;
    grow.threads = settings_.threads;
    if (Status s = grow.Run(); !s) return s;
    last_timings_.growth_seconds = seconds_since(started);
    return ok_status();
}

Result<BakedClip> bake_wind_clip(const TreeModel& model, const WindClipSettings& settings,
                                 const BakeProgressCallback& progress, CollisionReport* collisions,
                                 std::unique_ptr<Binding>* binding) {
    const Clock::time_point started = Clock::now();
    const char* where = "wind clip";
    if (Status s = check_seconds(where, "duration_seconds", settings.duration_seconds, 0.0,
                                 max_duration_seconds, true);
        !s)
        return s.error();
    if (Status s = check_fps(where, settings.fps); !s) return s.error();
    if (Status s =
            check_seconds(where, "warmup_seconds", settings.warmup_seconds, 0.0, 3600.0, false);
        !s)
        return s.error();
    const auto frames = static_cast<std::uint64_t>(
        std::max(1.0, std::round(settings.duration_seconds * settings.fps)));
    // The mesh alone already bounds the size: fail before building anything.
    if (Status s = check_clip_size(where, frames, model.mesh.vertex_count(), 0, settings.normals,
                                   settings.max_clip_bytes);
        !s)
        return s.error();

    TimelineSettings timeline_settings;
    timeline_settings.kind = ClipKind::wind;
    timeline_settings.wind = settings.wind;
    timeline_settings.springs = settings.springs;
    timeline_settings.rig = settings.rig;
    timeline_settings.global_weight = settings.global_weight;
    timeline_settings.seed = settings.seed;
    timeline_settings.threads = settings.threads;
    timeline_settings.normals = settings.normals;
    Result<Timeline> timeline = Timeline::create(model, timeline_settings);
    if (!timeline) return timeline.error();
    if (Status s = check_clip_size(where, frames, model.mesh.vertex_count(),
                                   timeline->binding().control_count(), settings.normals,
                                   settings.max_clip_bytes);
        !s)
        return s.error();
    if (Status s = timeline->simulate_to(settings.warmup_seconds); !s) return s.error();
    if (!settings.collisions.enabled) {
        Result<BakedClip> clip = record(*timeline, ClipKind::wind, settings.fps,
                                        settings.warmup_seconds, frames, progress, started);
        if (clip && binding) *binding = timeline->release_binding();
        return clip;
    }

    // Collisions: check each frame after its deformation; the response pushes on the next steps.
    const CollisionSettings& check = settings.collisions;
    if (!std::isfinite(check.lookahead_frames) || check.lookahead_frames < 0.0f ||
        check.lookahead_frames > 10.0f)
        return error(where, ".collisions.lookahead_frames = ", check.lookahead_frames,
                     " is out of range [0, 10]");
    CollisionOptions options;
    options.include_leaves = check.include_leaves;
    options.ignore_rest_pairs = check.ignore_rest_pairs;
    options.threads = settings.threads;
    Result<CollisionDetector> detector = CollisionDetector::create(model, options);
    if (!detector) return detector.error();
    std::optional<CollisionResponse> response;
    if (check.response) {
        Result<CollisionResponse> made = CollisionResponse::create(
            timeline->binding(), timeline->spring_model().vertex_stiffness(), check.strength,
            check.hold_seconds);
        if (!made) return made.error();
        response.emplace(std::move(*made));
    }
    CollisionReport report(model.branches.size(), check.include_leaves, check.response);
    report.set_rest_contacts(detector->rest_contacts());
    FrameCollisions frame, ahead, pushed;
    const std::size_t floats = timeline->positions().size();
    std::vector<float> force(check.response ? timeline->controls().size() : 0);
    // The response's look-ahead: the last frame's positions and the extrapolated mesh.
    std::vector<float> previous(check.response ? floats : 0), predicted(previous.size());
    if (check.iterations < 0 || check.iterations > CollisionSettings::max_iterations)
        return error(where, ".collisions.iterations = ", check.iterations, " is out of range [0, ",
                     CollisionSettings::max_iterations, "]");
    if (!std::isfinite(check.separation_margin) || check.separation_margin < 0.0f ||
        check.separation_margin > 1.0f)
        return error(where, ".collisions.separation_margin = ", check.separation_margin,
                     " m is out of range [0, 1]");
    // Projection: the state to move, and each cage vertex's inverse mass (0 when clamped).
    const int iterations = check.response ? check.iterations : 0;
    std::vector<float> state(iterations > 0 ? timeline->controls().size() : 0),
        velocities(state.size()), inverse_mass(state.size() / 3);
    const std::span<const float> masses = timeline->spring_model().vertex_masses();
    for (std::size_t k = 0; k < inverse_mass.size(); ++k)
        inverse_mass[k] = masses[k] > 0.0f ? 1.0f / masses[k] : 0.0f;
    auto after_frame = [&](std::uint64_t f, double time) -> Status {
        const std::span<const float> positions = timeline->positions();
        if (Status s = detector->check(positions, frame); !s) return s;
        // Project the contacts apart, deform again, check again: the frame kept is the last.
        for (int pass = 0; pass < iterations && !frame.contacts.empty(); ++pass) {
            SpringSimulation& simulation = timeline->simulation();
            const std::span<const float> shown = timeline->controls();
            std::copy(shown.begin(), shown.end(), state.begin());
            std::copy(simulation.velocities().begin(), simulation.velocities().end(),
                      velocities.begin());
            Result<std::size_t> applied =
                response->project(frame, inverse_mass, check.separation_margin, state, velocities);
            if (!applied) return applied.error();
            if (*applied == 0) break;
            if (Status s = simulation.set_state(state, velocities); !s) return s;
            if (Status s = timeline->recompute_frame(); !s) return s;
            if (Status s = detector->check(timeline->positions(), frame); !s) return s;
        }
        if (Status s = report.add_frame(f, time, frame); !s) return s;
        if (!response) return ok_status();
        ahead.contacts.clear();
        if (check.lookahead_frames > 0.0f && f > 0) {
            for (std::size_t i = 0; i < floats; ++i)
                predicted[i] = positions[i] + check.lookahead_frames * (positions[i] - previous[i]);
            if (Status s = detector->check(predicted, ahead); !s) return s;
        }
        std::copy(positions.begin(), positions.end(), previous.begin());
        // Push on the pairs crossing now or about to: the predicted contact where there is one.
        pushed.contacts.clear();
        std::size_t i = 0, j = 0;
        auto key = [](const BranchContact& c) {
            return std::uint64_t{c.branch_a} << 32 | c.branch_b;
        };
        while (i < frame.contacts.size() || j < ahead.contacts.size()) {
            if (j == ahead.contacts.size() ||
                (i < frame.contacts.size() && key(frame.contacts[i]) < key(ahead.contacts[j]))) {
                pushed.contacts.push_back(frame.contacts[i++]);
            } else {
                if (i < frame.contacts.size() && key(frame.contacts[i]) == key(ahead.contacts[j]))
                    ++i;
                pushed.contacts.push_back(ahead.contacts[j++]);
            }
        }
        if (Status s = response->forces(pushed, 1.0 / settings.fps, force); !s) return s;
        return timeline->set_external_force(force);
    };
    Result<BakedClip> clip =
        record(*timeline, ClipKind::wind, settings.fps, settings.warmup_seconds, frames, progress,
               started, after_frame);
    if (clip && collisions) *collisions = std::move(report);
    if (clip && binding) *binding = timeline->release_binding();
    return clip;
}

Result<BakedClip> bake_growth_clip(const TreeModel& model, const GrowthClipSettings& settings,
                                   const BakeProgressCallback& progress) {
    const Clock::time_point started = Clock::now();
    const char* where = "growth clip";
    if (Status s = settings.growth.validate("growth"); !s) return s.error();
    if (Status s =
            check_seconds(where, "settle_seconds", settings.settle_seconds, 0.0, 3600.0, false);
        !s)
        return s.error();
    if (Status s = check_fps(where, settings.fps); !s) return s.error();
    const double duration =
        static_cast<double>(settings.growth.growth_seconds) + settings.settle_seconds;
    if (Status s = check_seconds(where, "growth.growth_seconds + settle_seconds", duration, 0.0,
                                 max_duration_seconds, true);
        !s)
        return s.error();
    // Frames at 0, 1/fps, … up to the first at or after the end, so the last is full grown.
    const auto frames = static_cast<std::uint64_t>(std::ceil(duration * settings.fps - 1e-9)) + 1;
    if (Status s = check_clip_size(where, frames, model.mesh.vertex_count(), 0, settings.normals,
                                   settings.max_clip_bytes);
        !s)
        return s.error();
    if (settings.segments < 1 || settings.segments > 64)
        return error(where, ".segments = ", settings.segments, " is out of range [1, 64]");

    TimelineSettings timeline_settings;
    timeline_settings.kind = ClipKind::growth;
    timeline_settings.wind = settings.wind;
    timeline_settings.springs = settings.springs;
    timeline_settings.growth = settings.growth;
    timeline_settings.rig.segments = settings.segments;
    timeline_settings.global_weight = settings.global_weight;
    timeline_settings.seed = settings.seed;
    timeline_settings.threads = settings.threads;
    timeline_settings.normals = settings.normals;
    Result<Timeline> timeline = Timeline::create(model, timeline_settings);
    if (!timeline) return timeline.error();
    if (Status s = check_clip_size(where, frames, model.mesh.vertex_count(),
                                   timeline->binding().control_count(), settings.normals,
                                   settings.max_clip_bytes);
        !s)
        return s.error();
    return record(*timeline, ClipKind::growth, settings.fps, 0.0, frames, progress, started);
}

Result<Binding> build_wind_clip_binding(const TreeModel& model, const WindClipSettings& settings) {
    // As Timeline::create() builds it for a wind timeline.
    Result<CageRig> rig = build_cage_rig(model, settings.rig);
    if (!rig) return rig.error();
    BindOptions bind;
    bind.global_weight = settings.global_weight;
    bind.threads = settings.threads;
    return build_binding(model.mesh, *rig, bind);
}

}  // namespace treecage
