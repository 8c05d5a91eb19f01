#include "treecage/sim/spring_simulation.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include <glm/geometric.hpp>

namespace treecage {
namespace {

constexpr char state_magic[8] = {'T', 'C', 'S', 'P', 'R', 'I', 'N', 'G'};
constexpr std::uint32_t state_version = 1;
constexpr std::uint32_t byte_order_mark = 0x01020304u;
// Vertices of a cage's base ring, clamped to their carried rest position.
constexpr std::uint32_t clamped_vertices = 4;
constexpr std::uint64_t no_interval = ~std::uint64_t{0};
// Below this many cages, automatic threading uses one thread.
constexpr std::size_t threaded_cages = 2048;
// A box cage of at most 64 segments (CageRigOptions' limit) has 4·65 vertices.
constexpr std::size_t max_cage_vertices = 4 * 65;

glm::vec3 load3(const float* p) {
    return {p[0], p[1], p[2]};
}

void store3(float* p, glm::vec3 v) {
    p[0] = v.x;
    p[1] = v.y;
    p[2] = v.z;
}

template <class T>
void append_raw(std::vector<std::byte>& bytes, const T& value) {
    const auto* p = reinterpret_cast<const std::byte*>(&value);
    bytes.insert(bytes.end(), p, p + sizeof(T));
}

template <class T>
T read_raw(std::span<const std::byte> bytes, std::size_t& at) {
    T value;
    std::memcpy(&value, bytes.data() + at, sizeof(T));
    at += sizeof(T);
    return value;
}

}  // namespace

SpringSimulation::SpringSimulation(const SpringModel& model, int threads)
    : model_(&model),
      threads_(threads > 0                           ? threads
               : model.cage_count() < threaded_cages ? 1
                                                     : omp_get_max_threads()) {
    const std::size_t floats = 3 * model.vertex_count();
    controls_.assign(floats, 0.0f);
    velocities_.assign(floats, 0.0f);
    previous_controls_.assign(floats, 0.0f);
    displacement_.assign(floats, 0.0f);
    velocity_.assign(floats, 0.0f);
    acceleration_.assign(floats, 0.0f);
    force_.assign(floats, 0.0f);
    air_damping_.assign(model.vertex_count(), 0.0f);
    axis_.assign(model.cage_count(), glm::vec3(0.0f, 1.0f, 0.0f));
    own_axis_.assign(model.cage_count(), glm::vec3(0.0f, 1.0f, 0.0f));
    air_.assign(model.cage_count(), glm::vec3(0.0f));
    probes_.assign(model.cage_count(), WindProbe{});
    air_from_.assign(model.cage_count(), glm::vec3(0.0f));
    air_to_.assign(model.cage_count(), glm::vec3(0.0f));
    air_interval_.assign(model.cage_count(), no_interval);
    passed_load_.assign(model.cage_count(), glm::vec3(0.0f));
}

void SpringSimulation::reset() {
    std::fill(controls_.begin(), controls_.end(), 0.0f);
    std::fill(velocities_.begin(), velocities_.end(), 0.0f);
    std::fill(previous_controls_.begin(), previous_controls_.end(), 0.0f);
    step_count_ = 0;
    time_ = 0.0;
}

Status SpringSimulation::set_state(std::span<const float> controls,
                                   std::span<const float> velocities) {
    const std::size_t floats = controls_.size();
    if (controls.size() != floats || velocities.size() != floats)
        return Error{"springs: set_state needs " + std::to_string(floats) +
                     " floats of controls and of velocities"};
    const SpringModel& m = *model_;
    for (std::size_t i = 0; i < floats; ++i) {
        if (!std::isfinite(controls[i]) || !std::isfinite(velocities[i]))
            return Error{"springs: set_state: cage vertex " + std::to_string(i / 3) +
                         " is NaN or infinite"};
        if (m.mass_[i / 3] <= 0.0f && (controls[i] != 0.0f || velocities[i] != 0.0f))
            return Error{"springs: set_state: cage vertex " + std::to_string(i / 3) +
                         " is on a clamped base ring and must stay at rest"};
    }
    std::copy(controls.begin(), controls.end(), controls_.begin());
    std::copy(controls.begin(), controls.end(), previous_controls_.begin());
    std::copy(velocities.begin(), velocities.end(), velocities_.begin());
    // The state now belongs to the current time: the next step starts here.
    step_count_ = static_cast<std::uint64_t>(std::ceil(time_ / m.substep()));
    return ok_status();
}

Result<std::size_t> SpringSimulation::advance(double seconds, const WindField& wind,
                                              const SpringLoads& loads) {
    if (!std::isfinite(seconds) || seconds < 0.0)
        return Error{"springs: cannot advance by " + std::to_string(seconds) + " s"};
    return advance_to(time_ + seconds, wind, loads);
}

Result<std::size_t> SpringSimulation::advance_to(double target_time, const WindField& wind,
                                                 const SpringLoads& loads) {
    if (!std::isfinite(target_time) || target_time < time_)
        return Error{"springs: cannot advance from t = " + std::to_string(time_) + " s to " +
                     std::to_string(target_time) + " s"};
    const std::size_t cages = model_->cage_count();
    if (!loads.drag_scale.empty() && loads.drag_scale.size() != cages)
        return Error{"springs: " + std::to_string(loads.drag_scale.size()) + " drag scales for " +
                     std::to_string(cages) + " cages"};
    if (!loads.gravity_factor.empty() && loads.gravity_factor.size() != cages)
        return Error{"springs: " + std::to_string(loads.gravity_factor.size()) +
                     " gravity factors for " + std::to_string(cages) + " cages"};
    if (!loads.external_force.empty() && loads.external_force.size() != 3 * model_->vertex_count())
        return Error{"springs: " + std::to_string(loads.external_force.size()) +
                     " external force floats for " + std::to_string(model_->vertex_count()) +
                     " cage vertices"};
    for (std::size_t i = 0; i < loads.external_force.size(); ++i)
        if (!std::isfinite(loads.external_force[i]))
            return Error{"springs: external force on cage vertex " + std::to_string(i / 3) +
                         " is not finite"};
    for (std::size_t c = 0; c < loads.drag_scale.size(); ++c)
        if (!std::isfinite(loads.drag_scale[c]) || loads.drag_scale[c] < 0.0f)
            return Error{"springs: drag scale of cage " + std::to_string(c) + " is " +
                         std::to_string(loads.drag_scale[c])};
    for (std::size_t c = 0; c < loads.gravity_factor.size(); ++c)
        if (!std::isfinite(loads.gravity_factor[c]))
            return Error{"springs: gravity factor of cage " + std::to_string(c) + " is not finite"};

    // The state runs ahead: take steps until the last one ends at or after the target, so that
    // the target lies between the last two states and write_controls() interpolates, no lag.
    const double dt = model_->substep();
    auto end_of = [dt](std::uint64_t n) { return static_cast<double>(n) * dt; };
    std::uint64_t end = static_cast<std::uint64_t>(std::ceil(target_time / dt));
    while (end > 0 && end_of(end - 1) >= target_time)
        --end;
    while (end_of(end) < target_time)
        ++end;
    const std::uint64_t first = step_count_;
    const std::uint64_t last = std::max(end, first);

    const SpringModel& m = *model_;
    if (wind.fingerprint() != air_fingerprint_) {
        std::fill(air_interval_.begin(), air_interval_.end(), no_interval);
        air_fingerprint_ = wind.fingerprint();
    }
    for (std::size_t c = 0; c < cages; ++c)
        probes_[c] =
            wind.probe(m.cages_[c].wind_point, wind.branch_noise_offset(m.cages_[c].branch));
    const std::span<const std::uint32_t> levels(m.level_offsets_);
    const std::size_t level_count = levels.size() - 1;
#pragma omp parallel num_threads(threads_) if (threads_ > 1)
    for (std::uint64_t s = first; s < last; ++s) {
        for (std::size_t l = 0; l < level_count; ++l) {
#pragma omp for schedule(static)
            for (std::uint32_t i = levels[l]; i < levels[l + 1]; ++i)
                carry_cage(m.level_cages_[i]);
        }
#pragma omp for schedule(static)
        for (std::size_t c = 0; c < cages; ++c)
            force_cage(c, s, wind, loads);
#pragma omp for schedule(static)
        for (std::size_t c = 0; c < cages; ++c)
            gather_subtree_loads(c, wind.settings().air_density, loads);
        for (std::size_t l = 0; l < level_count; ++l) {
#pragma omp for schedule(static)
            for (std::uint32_t i = levels[l]; i < levels[l + 1]; ++i)
                integrate_cage(m.level_cages_[i]);
        }
    }
    step_count_ = last;
    time_ = target_time;
    return static_cast<std::size_t>(last - first);
}

namespace {

// M·X for a child cage: X holds the parent's #np vertices (xyz interleaved), M is stored by
// columns (#np × n). Vectorises over the child's vertices; the sum over j is in a fixed order.
void carry_columns(const float* columns, std::size_t n, std::size_t np, const float* X, float* x,
                   float* y, float* z) {
    for (std::size_t k = 0; k < n; ++k)
        x[k] = y[k] = z[k] = 0.0f;
    for (std::size_t j = 0; j < np; ++j) {
        const float* column = columns + j * n;
        const float a = X[3 * j], b = X[3 * j + 1], c = X[3 * j + 2];
        for (std::size_t k = 0; k < n; ++k) {
            x[k] += column[k] * a;
            y[k] += column[k] * b;
            z[k] += column[k] * c;
        }
    }
}

}  // namespace

void SpringSimulation::carry_cage(std::size_t c) {
    const SpringModel& m = *model_;
    const SpringCage& cage = m.cages_[c];
    const std::size_t n = cage.vertex_count;
    const std::size_t at = 3 * std::size_t{cage.first_vertex};
    const float* d = controls_.data() + at;
    const float* w = velocities_.data() + at;
    const float* rest = m.rest_.data() + at;
    float* D = displacement_.data() + at;
    float* V = velocity_.data() + at;
    glm::vec3 base(0.0f), tip(0.0f);
    if (cage.parent < 0) {
        for (std::size_t i = 0; i < 3 * n; ++i) {
            D[i] = d[i];
            V[i] = w[i];
        }
        for (std::size_t k = 0; k < 4; ++k) {
            base += load3(rest + 3 * k);
            tip += load3(rest + 3 * (n - 4 + k));
        }
    } else {
        const SpringCage& parent = m.cages_[static_cast<std::size_t>(cage.parent)];
        const std::size_t np = parent.vertex_count;
        const float* columns = m.carry_columns_.data() + m.carry_offsets_[c];
        float cx[max_cage_vertices], cy[max_cage_vertices], cz[max_cage_vertices];
        float vx[max_cage_vertices], vy[max_cage_vertices], vz[max_cage_vertices];
        carry_columns(columns, n, np, displacement_.data() + 3 * std::size_t{parent.first_vertex},
                      cx, cy, cz);
        carry_columns(columns, n, np, velocity_.data() + 3 * std::size_t{parent.first_vertex}, vx,
                      vy, vz);
        for (std::size_t k = 0; k < n; ++k) {
            const glm::vec3 carried(cx[k], cy[k], cz[k]);
            store3(D + 3 * k, carried + load3(d + 3 * k));
            store3(V + 3 * k, glm::vec3(vx[k], vy[k], vz[k]) + load3(w + 3 * k));
            const glm::vec3 carried_rest = load3(rest + 3 * k) + carried;
            if (k < 4) base += carried_rest;
            if (k >= n - 4) tip += carried_rest;
        }
    }
    const glm::vec3 axis = tip - base;
    const float length = glm::length(axis);
    axis_[c] = length > 0.0f ? axis / length : cage.rest_axis;
    // The cage's own deformed axis (its own deflection included): the bark's drag acts across
    // it, so a branch bent far downwind catches less wind, as a real one does.
    glm::vec3 own(0.0f);
    for (std::size_t k = 0; k < 4; ++k)
        own += load3(rest + 3 * (n - 4 + k)) + load3(D + 3 * (n - 4 + k)) - load3(rest + 3 * k) -
               load3(D + 3 * k);
    const float own_length = glm::length(own);
    own_axis_[c] = own_length > 0.0f ? own / own_length : axis_[c];
}

void SpringSimulation::force_cage(std::size_t c, std::uint64_t step, const WindField& wind,
                                  const SpringLoads& loads) {
    const SpringModel& m = *model_;
    const SpringSettings& settings = m.settings_;
    const SpringCage& cage = m.cages_[c];
    // The wind at this step, between the samples at the ends of its sample interval.
    const std::uint64_t every = m.wind_sample_steps_;
    const std::uint64_t interval = step / every;
    auto sample_time = [&](std::uint64_t i) { return static_cast<double>(i * every) * m.substep_; };
    if (air_interval_[c] != interval) {
        air_from_[c] = air_interval_[c] != no_interval && air_interval_[c] + 1 == interval
                           ? air_to_[c]
                           : wind.air_velocity(probes_[c], sample_time(interval));
        air_to_[c] = wind.air_velocity(probes_[c], sample_time(interval + 1));
        air_interval_[c] = interval;
    }
    const float blend = static_cast<float>(step - interval * every) / static_cast<float>(every);
    const glm::vec3 air = air_from_[c] + blend * (air_to_[c] - air_from_[c]);
    const float drag_scale = loads.drag_scale.empty() ? 1.0f : loads.drag_scale[c];
    const float gravity_factor = loads.gravity_factor.empty() ? 0.0f : loads.gravity_factor[c];
    const float rho = wind.settings().air_density;
    const glm::vec3 axis = own_axis_[c];
    const glm::vec3 down(0.0f, -settings.gravity * gravity_factor, 0.0f);
    const glm::vec3 gravity_across = down - glm::dot(down, axis) * axis;
    const float reconfiguration_speed = settings.leaf_reconfiguration_speed;
    air_[c] = air;
    for (std::uint32_t k = clamped_vertices; k < cage.vertex_count; ++k) {
        const std::size_t v = cage.first_vertex + k;
        const float mass = m.mass_[v];
        const glm::vec3 relative = air - load3(velocity_.data() + 3 * v);
        // Bark: a cylinder feels the flow across its axis only (independence principle).
        const glm::vec3 across = relative - glm::dot(relative, axis) * axis;
        const float across_speed = glm::length(across);
        const float speed = glm::length(relative);
        // Leaves: any direction; above the reconfiguration speed they fold into the flow.
        const float folding =
            speed > reconfiguration_speed
                ? std::pow(reconfiguration_speed / speed, settings.leaf_vogel_exponent)
                : 1.0f;
        const float bark = 0.5f * rho * drag_scale * m.bark_drag_area_[v] * across_speed;
        const float leaf = 0.5f * rho * drag_scale * m.leaf_drag_area_[v] * folding * speed;
        const glm::vec3 bark_force = bark * across;
        const glm::vec3 leaf_force = leaf * relative;
        const glm::vec3 external =
            loads.external_force.empty() ? glm::vec3(0.0f) : load3(&loads.external_force[3 * v]);
        store3(force_.data() + 3 * v,
               bark_force + leaf_force + m.weight_[v] * gravity_across + external);
        // |∂F/∂v| ≤ ρ·C_d·A·|v_rel|: the linearised drag damping, taken implicitly.
        air_damping_[v] = 2.0f * (bark + leaf) / mass;
    }

    const float* rest = m.rest_.data();
    for (std::uint32_t e = m.edge_offsets_[c]; e < m.edge_offsets_[c + 1]; ++e) {
        const StructuralSpring& spring = m.edges_[e];
        const glm::vec3 a = load3(rest + 3 * std::size_t{spring.a}) +
                            load3(displacement_.data() + 3 * std::size_t{spring.a});
        const glm::vec3 b = load3(rest + 3 * std::size_t{spring.b}) +
                            load3(displacement_.data() + 3 * std::size_t{spring.b});
        const glm::vec3 delta = b - a;
        const float length = glm::length(delta);
        if (length <= 0.0f) continue;
        const glm::vec3 pull = (spring.stiffness * (length - spring.rest_length) / length) * delta;
        if (m.mass_[spring.a] > 0.0f)
            store3(force_.data() + 3 * std::size_t{spring.a},
                   load3(force_.data() + 3 * std::size_t{spring.a}) + pull);
        if (m.mass_[spring.b] > 0.0f)
            store3(force_.data() + 3 * std::size_t{spring.b},
                   load3(force_.data() + 3 * std::size_t{spring.b}) - pull);
    }
}

void SpringSimulation::gather_subtree_loads(std::size_t a, float air_density,
                                            const SpringLoads& loads) {
    // The wind on each child's subtree as if it were rigidly attached to this cage: relative to
    // the child's carried velocity, not its own. The subtree's mass is lumped into this cage's
    // modal mass the same way, and no feedback from the children's swaying reaches the parent
    // (which would not conserve energy in this one-way scheme).
    const SpringModel& m = *model_;
    const SpringSettings& settings = m.settings_;
    const SpringCage& cage = m.cages_[a];
    const float* Va = velocity_.data() + 3 * std::size_t{cage.first_vertex};
    glm::vec3 passed(0.0f);
    std::uint32_t child = 0xffffffffu;
    glm::vec3 carried_velocity(0.0f);
    float shape = 0.0f;
    for (std::uint32_t i = m.passed_offsets_[a]; i < m.passed_offsets_[a + 1]; ++i) {
        const SpringModel::PassedLoad& pair = m.passed_[i];
        if (pair.child != child) {
            child = pair.child;
            shape = m.cages_[child].attach_shape;
            const float* mean = m.mean_carry_.data() + m.mean_carry_offsets_[child];
            carried_velocity = glm::vec3(0.0f);
            for (std::uint32_t j = 0; j < cage.vertex_count; ++j)
                carried_velocity += mean[j] * load3(Va + 3 * j);
        }
        const std::uint32_t g = pair.member;
        const glm::vec3 relative = air_[g] - carried_velocity;
        const glm::vec3 axis = own_axis_[g];
        const glm::vec3 across = relative - glm::dot(relative, axis) * axis;
        const float speed = glm::length(relative);
        const float folding = speed > settings.leaf_reconfiguration_speed
                                  ? std::pow(settings.leaf_reconfiguration_speed / speed,
                                             settings.leaf_vogel_exponent)
                                  : 1.0f;
        const float scale =
            0.5f * air_density * (loads.drag_scale.empty() ? 1.0f : loads.drag_scale[g]);
        passed += (shape * scale) * (m.bark_drag_total_[g] * glm::length(across) * across +
                                     m.leaf_drag_total_[g] * folding * speed * relative);
    }
    passed_load_[a] = passed;
}

void SpringSimulation::integrate_cage(std::size_t c) {
    const SpringModel& m = *model_;
    const SpringCage& cage = m.cages_[c];
    const std::size_t n = cage.vertex_count;
    const float dt = static_cast<float>(m.substep_);
    const glm::vec3 axis = axis_[c];
    const glm::vec3 passed = passed_load_[c];
    float ax[max_cage_vertices], ay[max_cage_vertices], az[max_cage_vertices];
    if (cage.parent >= 0) {
        const SpringCage& parent = m.cages_[static_cast<std::size_t>(cage.parent)];
        carry_columns(m.carry_columns_.data() + m.carry_offsets_[c], n, parent.vertex_count,
                      acceleration_.data() + 3 * std::size_t{parent.first_vertex}, ax, ay, az);
    } else {
        for (std::size_t k = 0; k < n; ++k)
            ax[k] = ay[k] = az[k] = 0.0f;
    }
    for (std::size_t k = 0; k < n; ++k) {
        const std::size_t v = cage.first_vertex + k;
        const glm::vec3 carried(ax[k], ay[k], az[k]);
        float* d = controls_.data() + 3 * v;
        float* w = velocities_.data() + 3 * v;
        store3(previous_controls_.data() + 3 * v, load3(d));
        if (k < clamped_vertices) {
            store3(acceleration_.data() + 3 * v, carried);
            continue;
        }
        const float mass = m.mass_[v];
        const glm::vec3 f = (load3(force_.data() + 3 * v) + m.load_share_[v] * passed) / mass;
        const glm::vec3 x = load3(d), u = load3(w);
        const float x_axial = glm::dot(x, axis), u_axial = glm::dot(u, axis),
                    f_axial = glm::dot(f, axis);
        const glm::vec3 x_across = x - x_axial * axis, u_across = u - u_axial * axis,
                        f_across = f - f_axial * axis;
        const float air = m.mass_[v] > 0.0f ? air_damping_[v] : 0.0f;
        const glm::vec3 a_across =
            (f_across - m.lateral_k_[v] * x_across - m.lateral_g_[v] * u_across) /
            (1.0f + dt * (m.lateral_g_[v] + air));
        const float a_axial = (f_axial - m.axial_k_[v] * x_axial - m.axial_g_[v] * u_axial) /
                              (1.0f + dt * (m.axial_g_[v] + air));
        const glm::vec3 acceleration = a_across + a_axial * axis;
        store3(acceleration_.data() + 3 * v, acceleration);
        const glm::vec3 u_next = u + dt * (acceleration - carried);
        store3(w, u_next);
        store3(d, x + dt * u_next);
    }
}

void SpringSimulation::write_controls(std::span<float> controls) const {
    const double dt = model_->substep();
    // time_ lies in ((step_count − 1)·dt, step_count·dt]: blend the last two states.
    double alpha = 1.0;
    if (step_count_ > 0)
        alpha = std::clamp((time_ - static_cast<double>(step_count_ - 1) * dt) / dt, 0.0, 1.0);
    const auto a = static_cast<float>(alpha);
    for (std::size_t i = 0; i < controls_.size(); ++i)
        controls[i] = previous_controls_[i] + a * (controls_[i] - previous_controls_[i]);
}

double SpringSimulation::energy() {
    const SpringModel& m = *model_;
    for (std::size_t l = 0; l + 1 < m.level_offsets_.size(); ++l)
        for (std::uint32_t i = m.level_offsets_[l]; i < m.level_offsets_[l + 1]; ++i)
            carry_cage(m.level_cages_[i]);
    double energy = 0.0;
    for (std::size_t c = 0; c < m.cage_count(); ++c) {
        const SpringCage& cage = m.cages_[c];
        const glm::vec3 axis = axis_[c];
        for (std::uint32_t k = clamped_vertices; k < cage.vertex_count; ++k) {
            const std::size_t v = cage.first_vertex + k;
            const glm::vec3 x = load3(controls_.data() + 3 * v);
            const glm::vec3 u = load3(velocities_.data() + 3 * v);
            const double axial = glm::dot(x, axis);
            const double across = glm::dot(x - static_cast<float>(axial) * axis,
                                           x - static_cast<float>(axial) * axis);
            const double k_across = m.stiffness_[v];
            const double k_axial = k_across * m.settings_.axial_stiffness_ratio;
            energy += 0.5 * m.mass_[v] * glm::dot(u, u) + 0.5 * k_across * across +
                      0.5 * k_axial * axial * axial;
        }
    }
    for (const StructuralSpring& spring : m.edges_) {
        const glm::vec3 a = load3(m.rest_.data() + 3 * std::size_t{spring.a}) +
                            load3(displacement_.data() + 3 * std::size_t{spring.a});
        const glm::vec3 b = load3(m.rest_.data() + 3 * std::size_t{spring.b}) +
                            load3(displacement_.data() + 3 * std::size_t{spring.b});
        const double stretch = glm::length(b - a) - spring.rest_length;
        energy += 0.5 * spring.stiffness * stretch * stretch;
    }
    return energy;
}

void SpringSimulation::save_state(std::vector<std::byte>& bytes) const {
    bytes.reserve(bytes.size() + 64 + 3 * sizeof(float) * controls_.size());
    for (char ch : state_magic)
        bytes.push_back(static_cast<std::byte>(ch));
    append_raw(bytes, state_version);
    append_raw(bytes, byte_order_mark);
    append_raw(bytes, model_->fingerprint());
    append_raw(bytes, static_cast<std::uint64_t>(model_->vertex_count()));
    append_raw(bytes, step_count_);
    append_raw(bytes, time_);
    for (const std::vector<float>* array : {&controls_, &velocities_, &previous_controls_}) {
        const auto* p = reinterpret_cast<const std::byte*>(array->data());
        bytes.insert(bytes.end(), p, p + array->size() * sizeof(float));
    }
}

Status SpringSimulation::restore_state(std::span<const std::byte> bytes) {
    const std::size_t floats = controls_.size();
    const std::size_t header =
        8 + 2 * sizeof(std::uint32_t) + 3 * sizeof(std::uint64_t) + sizeof(double);
    const std::size_t expected = header + 3 * floats * sizeof(float);
    if (bytes.size() != expected)
        return Error{"spring state: " + std::to_string(bytes.size()) + " bytes, expected " +
                     std::to_string(expected)};
    if (std::memcmp(bytes.data(), state_magic, sizeof state_magic) != 0)
        return Error{"spring state: not a saved spring state (bad magic)"};
    std::size_t at = sizeof state_magic;
    const auto version = read_raw<std::uint32_t>(bytes, at);
    const auto mark = read_raw<std::uint32_t>(bytes, at);
    const auto fingerprint = read_raw<std::uint64_t>(bytes, at);
    const auto vertices = read_raw<std::uint64_t>(bytes, at);
    const auto steps = read_raw<std::uint64_t>(bytes, at);
    const auto time = read_raw<double>(bytes, at);
    if (version != state_version)
        return Error{"spring state: version " + std::to_string(version) + ", expected " +
                     std::to_string(state_version)};
    if (mark != byte_order_mark) return Error{"spring state: saved with another byte order"};
    if (fingerprint != model_->fingerprint() || vertices != model_->vertex_count())
        return Error{"spring state: saved from a different spring model"};
    const double dt = model_->substep();
    const double end = static_cast<double>(steps) * dt;
    if (!std::isfinite(time) || time < 0.0 || time > end + 1e-9 ||
        (steps > 0 && time < end - dt - 1e-9))
        return Error{"spring state: time " + std::to_string(time) + " s does not match " +
                     std::to_string(steps) + " steps"};
    std::vector<float>* arrays[] = {&controls_, &velocities_, &previous_controls_};
    // Check everything before changing anything.
    for (std::size_t a = 0; a < 3; ++a)
        for (std::size_t i = 0; i < floats; ++i) {
            float value;
            std::memcpy(&value, bytes.data() + at + (a * floats + i) * sizeof(float), sizeof value);
            if (!std::isfinite(value))
                return Error{"spring state: non-finite value at cage vertex " +
                             std::to_string(i / 3)};
        }
    for (std::vector<float>* array : arrays) {
        std::memcpy(array->data(), bytes.data() + at, floats * sizeof(float));
        at += floats * sizeof(float);
    }
    step_count_ = steps;
    time_ = time;
    return ok_status();
}

}  // namespace treecage
