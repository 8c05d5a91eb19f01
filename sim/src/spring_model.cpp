#include "treecage/sim/spring_model.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <numbers>

#include <glm/geometric.hpp>

#include "check.hpp"
#include "noise.hpp"
#include "spring_math.hpp"

namespace treecage {
namespace {

using detail::check_range;

constexpr double pi = std::numbers::pi;

// Four-point Gauss–Legendre on [0, 1]: exact for polynomials of degree 7, so a uniform branch's
// integrals (φ² is degree 6) come out exactly.
constexpr std::array<double, 4> gauss_nodes = {0.0694318442029737, 0.3300094782075719,
                                               0.6699905217924281, 0.9305681557970263};
constexpr std::array<double, 4> gauss_weights = {0.1739274225687269, 0.3260725774312731,
                                                 0.3260725774312731, 0.1739274225687269};

// What one branch contributes, from its skeleton and its leaves.
struct BranchIntegrals {
    double arc_length = 0.0;
    double chord_length = 0.0;
    glm::dvec3 base{0.0}, axis{0.0, 1.0, 0.0};
    double bending = 0.0;     // K = 9E/L⁴ ∫ I(x)(1 − x/L)² dx, before stiffness_scale [N/m]
    double wood_mass = 0.0;   // ∫ ρπr² dx [kg]
    double modal_mass = 0.0;  // ∫ ρπr² ψ(x/L)² dx + Σ leaves σA ψ² [kg]
    double bark_area = 0.0;   // ∫ 2r dx [m²]
    double bark_modal = 0.0;  // ∫ 2r ψ dx [m²]
    double leaf_area = 0.0;   // Σ blade areas [m²]
    double leaf_modal = 0.0;  // Σ A ψ(s) [m²]
    double leaf_mass = 0.0;   // σ Σ A [kg]
};

std::string branch_label(const TreeModel& model, std::size_t b) {
    const std::string& name = model.branches[b].name;
    return name.empty() ? "branch " + std::to_string(b) : "branch '" + name + "'";
}

std::vector<BranchIntegrals> integrate_branches(const TreeModel& model,
                                                const SpringSettings& settings) {
    const double E = settings.elastic_modulus;
    const double rho = settings.wood_density;
    std::vector<BranchIntegrals> out(model.branches.size());
    for (std::size_t b = 0; b < model.branches.size(); ++b) {
        const std::vector<SkeletonPoint>& skeleton = model.branches[b].skeleton;
        BranchIntegrals& in = out[b];
        in.arc_length = skeleton_length(skeleton);
        in.base = glm::dvec3(skeleton.front().position);
        const glm::dvec3 chord = glm::dvec3(skeleton.back().position) - in.base;
        in.chord_length = glm::length(chord);
        if (in.chord_length > 0.0) in.axis = chord / in.chord_length;
        const double L = in.arc_length;
        if (L <= 0.0) continue;
        double x0 = 0.0;
        double stiffness_integral = 0.0;
        for (std::size_t i = 0; i + 1 < skeleton.size(); ++i) {
            const double length =
                glm::length(glm::dvec3(skeleton[i + 1].position - skeleton[i].position));
            const double r0 = skeleton[i].radius, r1 = skeleton[i + 1].radius;
            for (std::size_t q = 0; q < gauss_nodes.size(); ++q) {
                const double t = gauss_nodes[q];
                const double dx = gauss_weights[q] * length;
                const double r = r0 + t * (r1 - r0);
                const double s = (x0 + t * length) / L;
                const double psi = detail::cantilever_shape(s);
                const double area = pi * r * r;
                stiffness_integral += dx * (0.25 * pi * r * r * r * r) * (1.0 - s) * (1.0 - s);
                in.wood_mass += dx * rho * area;
                in.modal_mass += dx * rho * area * psi * psi;
                in.bark_area += dx * 2.0 * r;
                in.bark_modal += dx * 2.0 * r * psi;
            }
            x0 += length;
        }
        in.bending = 9.0 * E / (L * L * L * L) * stiffness_integral;
    }
    // Leaves: triangles whose three vertices are leaf vertices, on the first vertex's branch.
    const Mesh& mesh = model.mesh;
    const double sigma = settings.leaf_mass_per_area;
    for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
        const std::uint32_t i0 = mesh.indices[t], i1 = mesh.indices[t + 1],
                            i2 = mesh.indices[t + 2];
        if (mesh.materials[i0] != Material::leaf || mesh.materials[i1] != Material::leaf ||
            mesh.materials[i2] != Material::leaf)
            continue;
        BranchIntegrals& in = out[mesh.branch_ids[i0]];
        const glm::dvec3 p0(mesh.positions[i0]), p1(mesh.positions[i1]), p2(mesh.positions[i2]);
        const double area = 0.5 * glm::length(glm::cross(p1 - p0, p2 - p0));
        const glm::dvec3 centroid = (p0 + p1 + p2) / 3.0;
        const double s =
            in.chord_length > 0.0
                ? std::clamp(glm::dot(centroid - in.base, in.axis) / in.chord_length, 0.0, 1.0)
                : 1.0;
        const double psi = detail::cantilever_shape(s);
        in.leaf_area += area;
        in.leaf_modal += area * psi;
        in.leaf_mass += sigma * area;
        in.modal_mass += sigma * area * psi * psi;
    }
    return out;
}

// The attachment parameter, on `ancestor`, of the subtree that holds `branch`: the
// attach_parameter of the branch on the path whose parent is `ancestor`.
double attachment_on(const TreeModel& model, std::size_t branch, std::size_t ancestor) {
    std::size_t a = branch;
    while (model.branches[a].parent >= 0 &&
           static_cast<std::size_t>(model.branches[a].parent) != ancestor)
        a = static_cast<std::size_t>(model.branches[a].parent);
    return std::clamp(static_cast<double>(model.branches[a].attach_parameter), 0.0, 1.0);
}

std::uint64_t fingerprint_of(std::span<const float> values, std::uint64_t h) {
    for (float v : values) {
        std::uint32_t bits;
        std::memcpy(&bits, &v, sizeof bits);
        h = detail::mix64(h ^ bits);
    }
    return h;
}

}  // namespace

Status SpringSettings::validate(const std::string& where) const {
    const Status checks[] = {
        check_range(where, "elastic_modulus", elastic_modulus, 0.0, 1e13, true, "Pa"),
        check_range(where, "wood_density", wood_density, 0.0, 1e4, true, "kg/m^3"),
        check_range(where, "leaf_mass_per_area", leaf_mass_per_area, 0.0, 100.0, false, "kg/m^2"),
        check_range(where, "stiffness_scale", stiffness_scale, 0.0, 1e6, true, "(1)"),
        check_range(where, "max_frequency", max_frequency, 0.0, 1000.0, true, "Hz"),
        check_range(where, "damping_ratio", damping_ratio, 0.0, 0.9, false, "(1)"),
        check_range(where, "axial_stiffness_ratio", axial_stiffness_ratio, 1.0, 1000.0, false,
                    "(1)"),
        check_range(where, "structural_stiffness_ratio", structural_stiffness_ratio, 0.0, 100.0,
                    false, "(1)"),
        check_range(where, "base_stiffness_ratio", base_stiffness_ratio, 1.0, 1e6, false, "(1)"),
        check_range(where, "bark_drag_coefficient", bark_drag_coefficient, 0.0, 10.0, false, "(1)"),
        check_range(where, "leaf_drag_coefficient", leaf_drag_coefficient, 0.0, 10.0, false, "(1)"),
        check_range(where, "leaf_reconfiguration_speed", leaf_reconfiguration_speed, 0.0, 1000.0,
                    true, "m/s"),
        check_range(where, "leaf_vogel_exponent", leaf_vogel_exponent, 0.0, 1.0, false, "(1)"),
        check_range(where, "gravity", gravity, 0.0, 100.0, false, "m/s^2"),
        check_range(where, "max_substep", max_substep, 1e-6, 1.0, false, "s"),
        check_range(where, "wind_sample_interval", wind_sample_interval, 0.0, 1.0, true, "s"),
    };
    for (const Status& s : checks)
        if (!s) return s;
    return ok_status();
}

std::span<const float> SpringModel::carry_weights(std::size_t cage) const {
    return std::span<const float>(carry_).subspan(carry_offsets_[cage],
                                                  carry_offsets_[cage + 1] - carry_offsets_[cage]);
}

Result<SpringModel> SpringModel::build(const TreeModel& model, const CageRig& rig,
                                       const Binding& binding, const SpringSettings& settings) {
    if (Status s = settings.validate(); !s) return s.error();
    const std::size_t cage_count = rig.cages.size();
    const std::size_t vertex_count = rig.vertex_count();
    if (cage_count == 0) return Error{"springs: the rig has no cages"};
    if (binding.cage_count() != cage_count || binding.control_count() != vertex_count)
        return Error{"springs: the binding has " + std::to_string(binding.cage_count()) +
                     " cages and " + std::to_string(binding.control_count()) +
                     " controls, the rig " + std::to_string(cage_count) + " and " +
                     std::to_string(vertex_count) + ": it is not this rig's binding"};
    if (rig.branch_cage.size() != model.branches.size())
        return Error{"springs: the rig knows " + std::to_string(rig.branch_cage.size()) +
                     " branches, the tree has " + std::to_string(model.branches.size())};
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        const BoundCage& bound = binding.cages()[c];
        if (bound.first_control != cage.first_vertex || bound.vertex_count != cage.vertex_count ||
            bound.parent != cage.parent)
            return Error{"springs: cage " + std::to_string(c) +
                         " differs between the rig and the binding"};
        if (cage.vertex_count != 4u * static_cast<std::uint32_t>(cage.segments + 1) ||
            cage.segments < 1 || cage.segments > 64)
            return Error{"springs: cage " + std::to_string(c) +
                         " is not a box cage of 1 to 64 segments (4 vertices per ring)"};
        if (cage.branch >= model.branches.size())
            return Error{"springs: cage " + std::to_string(c) + " names branch " +
                         std::to_string(cage.branch) + ", which does not exist"};
    }

    const std::vector<BranchIntegrals> branch = integrate_branches(model, settings);
    const std::size_t branch_count = model.branches.size();
    std::vector<double> subtree_mass(branch_count, 0.0);
    for (std::size_t b = branch_count; b-- > 0;) {
        subtree_mass[b] += branch[b].wood_mass + branch[b].leaf_mass;
        const std::int32_t parent = model.branches[b].parent;
        if (parent >= 0) subtree_mass[static_cast<std::size_t>(parent)] += subtree_mass[b];
    }

    SpringModel out;
    out.settings_ = settings;
    out.cages_.resize(cage_count);
    out.rest_ = rig.rest_vertices;
    out.mass_.assign(vertex_count, 0.0f);
    out.weight_.assign(vertex_count, 0.0f);
    out.stiffness_.assign(vertex_count, 0.0f);
    out.load_share_.assign(vertex_count, 0.0f);
    out.bark_drag_area_.assign(vertex_count, 0.0f);
    out.leaf_drag_area_.assign(vertex_count, 0.0f);
    out.lateral_k_.assign(vertex_count, 0.0f);
    out.lateral_g_.assign(vertex_count, 0.0f);
    out.axial_k_.assign(vertex_count, 0.0f);
    out.axial_g_.assign(vertex_count, 0.0f);
    out.bark_drag_total_.assign(cage_count, 0.0f);
    out.leaf_drag_total_.assign(cage_count, 0.0f);

    // ---- Generalised (modal) mass and areas per cage: the branches it moves itself, then the
    // subtrees of its child cages, each weighted by the deflection shape where it sits.
    std::vector<double> modal_mass(cage_count, 0.0), bark_modal(cage_count, 0.0),
        leaf_modal(cage_count, 0.0), bark_total(cage_count, 0.0), leaf_total(cage_count, 0.0);
    for (std::size_t e = 0; e < branch_count; ++e) {
        const std::int32_t c = rig.branch_cage[e];
        if (c < 0) continue;
        const std::size_t b = rig.cages[static_cast<std::size_t>(c)].branch;
        const BranchIntegrals& in = branch[e];
        if (e == b) {
            modal_mass[c] += in.modal_mass;
            bark_modal[c] += in.bark_modal;
            leaf_modal[c] += in.leaf_modal;
        } else {
            const double psi = detail::cantilever_shape(attachment_on(model, e, b));
            modal_mass[c] += (in.wood_mass + in.leaf_mass) * psi * psi;
            bark_modal[c] += in.bark_area * psi;
            leaf_modal[c] += in.leaf_area * psi;
        }
        bark_total[c] += in.bark_area;
        leaf_total[c] += in.leaf_area;
    }
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        SpringCage& info = out.cages_[c];
        info.branch = cage.branch;
        info.parent = cage.parent;
        info.level = cage.level;
        info.first_vertex = cage.first_vertex;
        info.vertex_count = cage.vertex_count;
        if (cage.parent >= 0) {
            const std::size_t parent_branch =
                rig.cages[static_cast<std::size_t>(cage.parent)].branch;
            const double psi =
                detail::cantilever_shape(attachment_on(model, cage.branch, parent_branch));
            info.attach_shape = static_cast<float>(psi);
            modal_mass[static_cast<std::size_t>(cage.parent)] +=
                subtree_mass[cage.branch] * psi * psi;
        }
    }

    // ---- Per cage: stiffness, frequency, and the per-vertex split over its rings.
    const double ceiling = settings.max_frequency;
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        SpringCage& info = out.cages_[c];
        const BranchIntegrals& own = branch[cage.branch];
        const double stiffness = settings.stiffness_scale * own.bending;
        if (!(modal_mass[c] > 0.0) || !(stiffness > 0.0) || !std::isfinite(stiffness))
            return Error{"springs: " + branch_label(model, cage.branch) +
                         " has no mass or no bending stiffness (a zero radius or length?)"};
        const double f = std::sqrt(stiffness / modal_mass[c]) / (2.0 * pi);
        const double ratio = f / ceiling;
        const double f_used = f / std::pow(1.0 + ratio * ratio * ratio * ratio, 0.25);
        // The ceiling slows a stiff cage by giving it more inertia, not less stiffness: its
        // deflection under a load stays the cantilever's (so thicker and stiffer always means
        // less deflection, and a storm cannot blow a stubby twig about), only its sway is slower.
        const double omega = 2.0 * pi * f_used;
        const double tip_stiffness = stiffness;
        const double inertia = stiffness / (omega * omega);
        info.bending_stiffness = static_cast<float>(stiffness);
        info.modal_mass = static_cast<float>(modal_mass[c]);
        info.inertia = static_cast<float>(inertia);
        info.physical_frequency = static_cast<float>(f);
        info.natural_frequency = static_cast<float>(f_used);
        info.subtree_mass = static_cast<float>(subtree_mass[cage.branch]);
        info.bark_area = static_cast<float>(bark_total[c]);
        info.leaf_area = static_cast<float>(leaf_total[c]);
        info.length = static_cast<float>(own.chord_length);
        info.rest_axis = cage.box.axes[2];
        out.bark_drag_total_[c] =
            static_cast<float>(settings.bark_drag_coefficient * bark_total[c]);
        out.leaf_drag_total_[c] =
            static_cast<float>(settings.leaf_drag_coefficient * leaf_total[c]);

        const std::span<const float> rest = rig.cage_vertices(c);
        glm::dvec3 centroid(0.0);
        for (std::uint32_t k = 0; k < cage.vertex_count; ++k)
            centroid += glm::dvec3(rest[3 * k], rest[3 * k + 1], rest[3 * k + 2]);
        info.wind_point = glm::vec3(centroid / static_cast<double>(cage.vertex_count));

        // Ring r's share w_r ∝ ψ(s_r) of the mass and the load, its stiffness k·w_r/ψ_r: each
        // ring then deflects as ψ(s_r) × the tip under the cage's load and under the carried
        // acceleration, and the tip ring has exactly the cage's frequency.
        const int rings = cage.segments + 1;
        const double chord = own.chord_length > 0.0 ? own.chord_length : own.arc_length;
        std::vector<double> psi(static_cast<std::size_t>(rings), 0.0);
        double psi_sum = 0.0;
        for (int r = 1; r < rings; ++r) {
            const glm::dvec3 corner(rest[12 * r], rest[12 * r + 1], rest[12 * r + 2]);
            const double s =
                glm::dot(corner - glm::dvec3(cage.box.origin), glm::dvec3(cage.box.axes[2])) /
                chord;
            psi[r] = std::max(detail::cantilever_shape(std::clamp(s, 0.0, 1.0)),
                              1.0 / settings.base_stiffness_ratio);
            psi_sum += psi[r];
        }
        for (int r = 1; r < rings; ++r) {
            const double w = psi[r] / psi_sum;
            for (int i = 0; i < 4; ++i) {
                const std::size_t v = cage.first_vertex + static_cast<std::size_t>(4 * r + i);
                out.mass_[v] = static_cast<float>(inertia * w / 4.0);
                out.weight_[v] = static_cast<float>(modal_mass[c] * w / 4.0);
                out.stiffness_[v] = static_cast<float>(tip_stiffness * w / (4.0 * psi[r]));
                out.load_share_[v] = static_cast<float>(w / 4.0);
                out.bark_drag_area_[v] =
                    static_cast<float>(settings.bark_drag_coefficient * bark_modal[c] * w / 4.0);
                out.leaf_drag_area_[v] =
                    static_cast<float>(settings.leaf_drag_coefficient * leaf_modal[c] * w / 4.0);
            }
        }

        // Structural springs along the box edges: the rings above the base and the edges
        // between consecutive rings (none between two clamped vertices).
        out.edge_offsets_.push_back(static_cast<std::uint32_t>(out.edges_.size()));
        auto add_edge = [&](std::uint32_t a, std::uint32_t b) {
            const std::uint32_t ga = cage.first_vertex + a, gb = cage.first_vertex + b;
            const glm::vec3 pa(rest[3 * a], rest[3 * a + 1], rest[3 * a + 2]);
            const glm::vec3 pb(rest[3 * b], rest[3 * b + 1], rest[3 * b + 2]);
            const float ka = out.stiffness_[ga], kb = out.stiffness_[gb];
            const float k = ka > 0.0f && kb > 0.0f ? 0.5f * (ka + kb) : std::max(ka, kb);
            out.edges_.push_back(
                {ga, gb, glm::length(pb - pa), settings.structural_stiffness_ratio * k});
        };
        for (std::uint32_t r = 0; r < static_cast<std::uint32_t>(rings); ++r)
            for (std::uint32_t i = 0; i < 4; ++i) {
                if (r > 0) add_edge(4 * r + i, 4 * r + (i + 1) % 4);
                if (r + 1 < static_cast<std::uint32_t>(rings)) add_edge(4 * r + i, 4 * (r + 1) + i);
            }
    }
    out.edge_offsets_.push_back(static_cast<std::uint32_t>(out.edges_.size()));

    // ---- Carrying weights, levels, children.
    out.carry_offsets_.assign(cage_count + 1, 0);
    for (std::size_t c = 0; c < cage_count; ++c) {
        const std::span<const float> m = binding.carry_weights(c);
        out.carry_.insert(out.carry_.end(), m.begin(), m.end());
        out.carry_offsets_[c + 1] = static_cast<std::uint32_t>(out.carry_.size());
        if (rig.cages[c].parent >= 0) {
            const std::size_t n = rig.cages[c].vertex_count;
            const std::size_t np =
                rig.cages[static_cast<std::size_t>(rig.cages[c].parent)].vertex_count;
            if (m.size() != n * np)
                return Error{"springs: the binding's carrying weights of cage " +
                             std::to_string(c) + " have the wrong size"};
            for (std::size_t j = 0; j < np; ++j)
                for (std::size_t k = 0; k < n; ++k)
                    out.carry_columns_.push_back(m[k * np + j]);
        }
    }
    int max_level = 0;
    for (const SpringCage& cage : out.cages_)
        max_level = std::max(max_level, cage.level);
    out.level_offsets_.assign(static_cast<std::size_t>(max_level) + 2, 0);
    for (const SpringCage& cage : out.cages_)
        ++out.level_offsets_[static_cast<std::size_t>(cage.level) + 1];
    for (std::size_t l = 0; l + 1 < out.level_offsets_.size(); ++l)
        out.level_offsets_[l + 1] += out.level_offsets_[l];
    out.level_cages_.resize(cage_count);
    {
        std::vector<std::uint32_t> cursor(out.level_offsets_.begin(), out.level_offsets_.end() - 1);
        for (std::size_t c = 0; c < cage_count; ++c)
            out.level_cages_[cursor[static_cast<std::size_t>(out.cages_[c].level)]++] =
                static_cast<std::uint32_t>(c);
    }
    // Every cage g loads each of its ancestors a through the child c of a that holds it.
    std::vector<std::vector<SpringModel::PassedLoad>> passed(cage_count);
    for (std::size_t g = 0; g < cage_count; ++g)
        for (std::int32_t c = static_cast<std::int32_t>(g); out.cages_[c].parent >= 0;
             c = out.cages_[c].parent)
            passed[static_cast<std::size_t>(out.cages_[c].parent)].push_back(
                {static_cast<std::uint32_t>(c), static_cast<std::uint32_t>(g)});
    out.passed_offsets_.assign(cage_count + 1, 0);
    for (std::size_t a = 0; a < cage_count; ++a) {
        out.passed_.insert(out.passed_.end(), passed[a].begin(), passed[a].end());
        out.passed_offsets_[a + 1] = static_cast<std::uint32_t>(out.passed_.size());
    }
    out.mean_carry_offsets_.assign(cage_count + 1, 0);
    for (std::size_t c = 0; c < cage_count; ++c) {
        if (out.cages_[c].parent >= 0) {
            const std::size_t n = out.cages_[c].vertex_count;
            const std::size_t np =
                out.cages_[static_cast<std::size_t>(out.cages_[c].parent)].vertex_count;
            const std::span<const float> m = out.carry_weights(c);
            for (std::size_t j = 0; j < np; ++j) {
                double sum = 0.0;
                for (std::size_t k = 0; k < n; ++k)
                    sum += m[k * np + j];
                out.mean_carry_.push_back(static_cast<float>(sum / static_cast<double>(n)));
            }
        }
        out.mean_carry_offsets_[c + 1] = static_cast<std::uint32_t>(out.mean_carry_.size());
    }

    // ---- The step: Gershgorin's bound on the highest frequency of the linearised system (own
    // spring along the axis, the stiffer direction, plus twice the vertex's edge stiffnesses),
    // and ω_max·dt ≤ 1, half of symplectic Euler's limit of 2.
    std::vector<double> edge_sum(vertex_count, 0.0);
    for (const StructuralSpring& e : out.edges_) {
        edge_sum[e.a] += e.stiffness;
        edge_sum[e.b] += e.stiffness;
    }
    double omega_max_squared = 0.0;
    for (std::size_t v = 0; v < vertex_count; ++v) {
        if (out.mass_[v] <= 0.0f) continue;
        const double own = settings.axial_stiffness_ratio * out.stiffness_[v] / out.mass_[v];
        omega_max_squared = std::max(omega_max_squared, own + 2.0 * edge_sum[v] / out.mass_[v]);
    }
    out.max_angular_frequency_ = std::sqrt(omega_max_squared);
    out.substep_ =
        std::min(static_cast<double>(settings.max_substep),
                 out.max_angular_frequency_ > 0.0 ? 1.0 / out.max_angular_frequency_ : 1.0);
    out.wind_sample_steps_ = static_cast<std::uint32_t>(
        std::clamp(std::floor(static_cast<double>(settings.wind_sample_interval) / out.substep_),
                   1.0, 1000.0));
    for (std::size_t v = 0; v < vertex_count; ++v) {
        if (out.mass_[v] <= 0.0f) continue;
        const double omega = std::sqrt(static_cast<double>(out.stiffness_[v]) / out.mass_[v]);
        const detail::MatchedOscillator lateral =
            detail::matched_oscillator(omega, settings.damping_ratio, out.substep_);
        const detail::MatchedOscillator axial = detail::matched_oscillator(
            omega * std::sqrt(static_cast<double>(settings.axial_stiffness_ratio)),
            settings.damping_ratio, out.substep_);
        out.lateral_k_[v] = static_cast<float>(lateral.stiffness);
        out.lateral_g_[v] = static_cast<float>(lateral.damping);
        out.axial_k_[v] = static_cast<float>(axial.stiffness);
        out.axial_g_[v] = static_cast<float>(axial.damping);
    }

    std::uint64_t h = detail::mix64(vertex_count ^ (cage_count << 32));
    std::uint64_t dt_bits;
    std::memcpy(&dt_bits, &out.substep_, sizeof dt_bits);
    h = detail::mix64(h ^ dt_bits);
    h = detail::mix64(h ^ out.wind_sample_steps_);
    h = fingerprint_of(out.mass_, h);
    h = fingerprint_of(out.weight_, h);
    h = fingerprint_of(out.stiffness_, h);
    h = fingerprint_of(out.carry_, h);
    h = fingerprint_of(out.bark_drag_area_, h);
    h = fingerprint_of(out.leaf_drag_area_, h);
    h = fingerprint_of(out.bark_drag_total_, h);
    h = fingerprint_of(out.leaf_drag_total_, h);
    h = fingerprint_of(out.rest_, h);
    out.fingerprint_ = h;
    return out;
}

}  // namespace treecage
