#include "treecage/sim/growth.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>

#include <glm/geometric.hpp>

#include "check.hpp"

namespace treecage {
namespace {

using detail::check_range;

double logistic(double x) {
    return 1.0 / (1.0 + std::exp(-x));
}

// The logistic curve with steepness k over u ∈ [0, 1], normalised to go from exactly 0 to
// exactly 1 (so that every branch is exactly full grown at its period's end).
double growth_curve(double u, double k) {
    if (u <= 0.0) return 0.0;
    if (u >= 1.0) return 1.0;
    const double low = logistic(-0.5 * k), high = logistic(0.5 * k);
    return (logistic(k * (u - 0.5)) - low) / (high - low);
}

// Inverse of growth_curve: the u at which the curve reaches y.
double growth_curve_inverse(double y, double k) {
    if (y <= 0.0) return 0.0;
    if (y >= 1.0) return 1.0;
    const double low = logistic(-0.5 * k), high = logistic(0.5 * k);
    const double q = low + y * (high - low);
    return std::clamp(0.5 + std::log(q / (1.0 - q)) / k, 0.0, 1.0);
}

bool overlaps_partly(std::span<const float> a, std::span<const float> b) {
    if (a.empty() || b.empty()) return false;
    if (a.data() == b.data() && a.size() == b.size()) return false;
    const float* a_end = a.data() + a.size();
    const float* b_end = b.data() + b.size();
    return a.data() < b_end && b.data() < a_end;
}

}  // namespace

Status GrowthSettings::validate(const std::string& where) const {
    const Status checks[] = {
        check_range(where, "growth_seconds", growth_seconds, 0.0, 86400.0, true, "s"),
        check_range(where, "seedling_fraction", seedling_fraction, 0.0, 0.999, false, "(1)"),
        check_range(where, "steepness", steepness, 0.0, 50.0, true, "(1)"),
        check_range(where, "bud_delay", bud_delay, 0.0, 1.0, false, "(1)"),
        check_range(where, "duration_exponent", duration_exponent, 0.0, 2.0, false, "(1)"),
        check_range(where, "pipe_exponent", pipe_exponent, 1.0, 4.0, false, "(1)"),
        check_range(where, "min_own_radius", min_own_radius, 0.0, 1.0, false, "(1)"),
        check_range(where, "max_sag_ratio", max_sag_ratio, 1.0, 100.0, false, "(1)"),
    };
    for (const Status& s : checks)
        if (!s) return s;
    return ok_status();
}

Result<GrowthSchedule> GrowthSchedule::build(const TreeModel& model, const CageRig& rig,
                                             const GrowthSettings& settings) {
    if (Status s = settings.validate(); !s) return s.error();
    const std::size_t branch_count = model.branches.size();
    if (branch_count == 0) return Error{"growth: the tree has no branches"};
    if (rig.branch_cage.size() != branch_count)
        return Error{"growth: the rig knows " + std::to_string(rig.branch_cage.size()) +
                     " branches, the tree has " + std::to_string(branch_count)};
    for (std::size_t b = 0; b < branch_count; ++b) {
        const std::int32_t parent = model.branches[b].parent;
        if ((b == 0) != (parent < 0) || (parent >= 0 && static_cast<std::size_t>(parent) >= b))
            return Error{"growth: branch " + std::to_string(b) + " has parent " +
                         std::to_string(parent) +
                         "; the trunk must be branch 0 and parents must come first"};
        if (model.branches[b].skeleton.size() < 2)
            return Error{"growth: branch " + std::to_string(b) + " has no skeleton"};
    }

    GrowthSchedule out;
    out.settings_ = settings;
    const double k = settings.steepness;
    const double seedling = settings.seedling_fraction;
    const double trunk_length =
        std::max(static_cast<double>(skeleton_length(model.branches[0].skeleton)), 1e-9);

    // ---- Birth times and periods in units of the trunk's period, then scaled to the clip.
    out.births_.assign(branch_count, 0.0);
    out.periods_.assign(branch_count, 1.0);
    out.attach_.assign(branch_count, 0.0f);
    out.parents_.resize(branch_count);
    for (std::size_t b = 0; b < branch_count; ++b) {
        const Branch& branch = model.branches[b];
        out.parents_[b] = branch.parent;
        const double length = skeleton_length(branch.skeleton);
        out.periods_[b] =
            std::pow(std::max(length, 1e-9) / trunk_length, settings.duration_exponent);
        if (b == 0) continue;
        const double s = std::clamp(static_cast<double>(branch.attach_parameter), 0.0, 1.0);
        out.attach_[b] = static_cast<float>(s);
        const std::size_t p = static_cast<std::size_t>(branch.parent);
        // When the parent's length fraction reaches s: the bud at s exists from then on.
        const double reached = p == 0 ? growth_curve_inverse((s - seedling) / (1.0 - seedling), k)
                                      : growth_curve_inverse(s, k);
        out.births_[b] = out.births_[p] + reached * out.periods_[p] + settings.bud_delay;
    }
    double raw_end = 0.0;
    for (std::size_t b = 0; b < branch_count; ++b)
        raw_end = std::max(raw_end, out.births_[b] + out.periods_[b]);
    const double to_seconds = settings.growth_seconds / raw_end;
    for (std::size_t b = 0; b < branch_count; ++b) {
        out.births_[b] *= to_seconds;
        out.periods_[b] *= to_seconds;
    }

    // ---- Radii: each branch's own share by the pipe model at full size, floored.
    const double n = settings.pipe_exponent;
    std::vector<double> children_sum(branch_count, 0.0);
    for (std::size_t b = 1; b < branch_count; ++b)
        children_sum[static_cast<std::size_t>(model.branches[b].parent)] +=
            std::pow(static_cast<double>(model.branches[b].skeleton.front().radius), n);
    out.own_radius_.resize(branch_count);
    for (std::size_t b = 0; b < branch_count; ++b) {
        const double r =
            std::max(static_cast<double>(model.branches[b].skeleton.front().radius), 0.0);
        const double own_n =
            std::max(std::pow(r, n) - children_sum[b], std::pow(settings.min_own_radius * r, n));
        out.own_radius_[b] = static_cast<float>(std::pow(own_n, 1.0 / n));
    }
    out.trunk_seedling_ = static_cast<float>(seedling);
    out.full_radius_.assign(branch_count, 0.0f);
    {
        // The same formula as evaluate() with every λ = 1.
        std::vector<double> sum(branch_count, 0.0);
        for (std::size_t b = branch_count; b-- > 0;) {
            const double own = out.own_radius_[b];
            const double radius = std::pow(std::pow(own, n) + sum[b], 1.0 / n);
            out.full_radius_[b] = static_cast<float>(radius);
            if (b > 0) sum[static_cast<std::size_t>(out.parents_[b])] += std::pow(radius, n);
        }
    }

    // ---- Cages: every branch with vertices must have its own.
    const BranchVertices own_vertices = branch_vertices(model);
    int highest_order = 1;
    for (const Branch& branch : model.branches)
        highest_order = std::max(highest_order, branch.order);
    for (std::size_t b = 0; b < branch_count; ++b) {
        if (own_vertices.of(b).empty()) continue;
        const std::int32_t c = rig.branch_cage[b];
        if (c < 0 || static_cast<std::size_t>(c) >= rig.cages.size() ||
            rig.cages[static_cast<std::size_t>(c)].branch != b)
            return Error{"growth: branch " + std::to_string(b) + " ('" + model.branches[b].name +
                         "', order " + std::to_string(model.branches[b].order) +
                         ") has no cage of its own; growth needs a rig of depth " +
                         std::to_string(highest_order) + " (the tree's highest order)"};
    }
    const std::size_t cage_count = rig.cages.size();
    out.rest_vertices_ = rig.rest_vertices;
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        if (cage.vertex_count != 4u * static_cast<std::uint32_t>(cage.segments + 1))
            return Error{"growth: cage " + std::to_string(c) + " is not a box cage"};
        if (cage.parent >= static_cast<std::int32_t>(c))
            return Error{"growth: cage " + std::to_string(c) + " comes before its parent"};
        out.cage_branch_.push_back(cage.branch);
        out.cage_parent_.push_back(cage.parent);
        out.cage_first_vertex_.push_back(cage.first_vertex);
        out.cage_vertex_count_.push_back(cage.vertex_count);
        out.cage_segments_.push_back(cage.segments);
        out.cage_rest_base_.push_back(cage.box.origin);
        out.cage_rest_axis_.push_back(cage.box.axes[2]);
        // The base (frame coordinates 0) in the box: bilinear across, linear along a segment.
        const glm::vec3 extent = cage.box.extent();
        const float u =
            extent.x > 0.0f ? std::clamp(-cage.box.lower.x / extent.x, 0.0f, 1.0f) : 0.5f;
        const float v =
            extent.y > 0.0f ? std::clamp(-cage.box.lower.y / extent.y, 0.0f, 1.0f) : 0.5f;
        const std::span<const float> rest = rig.cage_vertices(c);
        auto ring_z = [&](int ring) {
            const glm::vec3 p(rest[12 * ring], rest[12 * ring + 1], rest[12 * ring + 2]);
            return glm::dot(p - cage.box.origin, cage.box.axes[2]);
        };
        int segment = 0;
        while (segment + 1 < cage.segments && ring_z(segment + 1) < 0.0f)
            ++segment;
        const float z0 = ring_z(segment), z1 = ring_z(segment + 1);
        const float t = z1 > z0 ? std::clamp(-z0 / (z1 - z0), 0.0f, 1.0f) : 0.0f;
        out.cage_base_segment_.push_back(segment);
        out.cage_base_weights_.push_back({u, v, t});
    }
    out.vertex_cages_.assign(model.mesh.vertex_count(), no_cage);
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        const std::uint32_t b = model.mesh.branch_ids[v];
        if (b >= branch_count)
            return Error{"growth: vertex " + std::to_string(v) + " is on branch " +
                         std::to_string(b) + ", which does not exist"};
        if (rig.branch_cage[b] >= 0) out.vertex_cages_[v] = std::uint32_t(rig.branch_cage[b]);
    }
    return out;
}

float GrowthSchedule::length_fraction(std::size_t branch, double time) const {
    if (time >= end_time()) return 1.0f;
    const double u = (time - births_[branch]) / periods_[branch];
    const double g = growth_curve(u, settings_.steepness);
    if (branch == 0) {
        // 1 − (1 − seed)(1 − g): exactly 1 when g is.
        const double seed = trunk_seedling_;
        return static_cast<float>(1.0 - (1.0 - seed) * (1.0 - g));
    }
    return static_cast<float>(g);
}

void GrowthSchedule::evaluate(double time, std::span<float> length_fractions,
                              std::span<float> radius_fractions, std::span<float> radii) const {
    const std::size_t count = branch_count();
    if (time >= end_time()) {
        std::fill(length_fractions.begin(), length_fractions.end(), 1.0f);
        std::fill(radius_fractions.begin(), radius_fractions.end(), 1.0f);
        if (!radii.empty()) std::copy(full_radius_.begin(), full_radius_.end(), radii.begin());
        return;
    }
    const double n = settings_.pipe_exponent;
    // radius_fractions holds Σ_children r_c^n until a branch's own turn (children come after
    // their parents, so a reverse sweep finishes every child before its parent).
    std::fill(radius_fractions.begin(), radius_fractions.end(), 0.0f);
    for (std::size_t b = count; b-- > 0;) {
        const float lambda = length_fraction(b, time);
        length_fractions[b] = lambda;
        const double own = static_cast<double>(own_radius_[b]) * lambda;
        const double radius = std::pow(std::pow(own, n) + radius_fractions[b], 1.0 / n);
        radius_fractions[b] = full_radius_[b] > 0.0f
                                  ? std::min(static_cast<float>(radius / full_radius_[b]), 1.0f)
                                  : 0.0f;
        if (!radii.empty()) radii[b] = static_cast<float>(radius);
        if (b > 0)
            radius_fractions[static_cast<std::size_t>(parents_[b])] +=
                static_cast<float>(std::pow(radius, n));
    }
}

void GrowthSchedule::cage_transforms(std::span<const float> length_fractions,
                                     std::span<const float> radius_fractions,
                                     std::span<const float> cage_positions,
                                     std::span<float> transforms,
                                     std::span<float> normal_transforms) const {
    const std::size_t cages = cage_count();
    for (std::size_t c = 0; c < cages; ++c) {
        const std::size_t b = cage_branch_[c];
        const float lambda = length_fractions[b], sigma = radius_fractions[b];
        const std::size_t first = cage_first_vertex_[c];
        const std::size_t count = cage_vertex_count_[c];
        auto position = [&](std::size_t k) {
            const float* p = cage_positions.data() + 3 * (first + k);
            return glm::vec3(p[0], p[1], p[2]);
        };
        auto displacement = [&](std::size_t k) {
            const float* r = rest_vertices_.data() + 3 * (first + k);
            return position(k) - glm::vec3(r[0], r[1], r[2]);
        };
        // The deformed base: the rest base moved by the cage's own displacement there.
        const glm::vec3 w = cage_base_weights_[c];
        const std::size_t ring = 4 * static_cast<std::size_t>(cage_base_segment_[c]);
        const float corner[4] = {(1 - w.x) * (1 - w.y), w.x * (1 - w.y), w.x * w.y,
                                 (1 - w.x) * w.y};
        glm::vec3 moved(0.0f);
        for (std::size_t i = 0; i < 4; ++i)
            moved +=
                corner[i] * ((1 - w.z) * displacement(ring + i) + w.z * displacement(ring + 4 + i));
        const glm::vec3 base = cage_rest_base_[c] + moved;
        // The deformed axis: from the base ring's centre to the tip ring's.
        glm::vec3 axis = (position(count - 4) + position(count - 3) + position(count - 2) +
                          position(count - 1)) -
                         (position(0) + position(1) + position(2) + position(3));
        const float axis_length = glm::length(axis);
        axis = axis_length > 0.0f ? axis / axis_length : cage_rest_axis_[c];

        // S = σ·I + (λ − σ)·a·aᵀ; A_c(x) = A_parent(b) + S·(x − b).
        float S[3][3];
        float C[3][3];
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                const float aa = axis[i] * axis[j];
                S[i][j] = (i == j ? sigma : 0.0f) + (lambda - sigma) * aa;
                C[i][j] = (i == j ? lambda : 0.0f) + (sigma - lambda) * aa;
            }
        glm::vec3 anchor = base;
        if (cage_parent_[c] >= 0) {
            const float* A = transforms.data() +
                             growth_transform_floats * static_cast<std::size_t>(cage_parent_[c]);
            for (int i = 0; i < 3; ++i)
                anchor[i] = A[4 * i] * base.x + A[4 * i + 1] * base.y + A[4 * i + 2] * base.z +
                            A[4 * i + 3];
        }
        float* T = transforms.data() + growth_transform_floats * c;
        for (int i = 0; i < 3; ++i) {
            T[4 * i] = S[i][0];
            T[4 * i + 1] = S[i][1];
            T[4 * i + 2] = S[i][2];
            T[4 * i + 3] = anchor[i] - (S[i][0] * base.x + S[i][1] * base.y + S[i][2] * base.z);
        }
        if (!normal_transforms.empty()) {
            float* N = normal_transforms.data() + growth_normal_floats * c;
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j)
                    N[3 * i + j] = C[i][j];
        }
    }
}

void GrowthSchedule::cage_loads(std::span<const float> length_fractions,
                                std::span<const float> radius_fractions,
                                std::span<float> drag_scale,
                                std::span<float> gravity_factor) const {
    for (std::size_t c = 0; c < cage_count(); ++c) {
        const std::size_t b = cage_branch_[c];
        const float lambda = length_fractions[b], sigma = radius_fractions[b];
        drag_scale[c] = lambda * sigma;
        float factor = 0.0f;
        if (settings_.sag && lambda > 0.0f && sigma > 0.0f) {
            // The sag angle of a cantilever under its weight goes as L³/r²: relative to the
            // full-grown tree's (already in the rest pose), λ³/σ².
            const float ratio =
                std::min(lambda * lambda * lambda / (sigma * sigma), settings_.max_sag_ratio);
            factor = ratio - 1.0f;
        }
        gravity_factor[c] = factor;
    }
}

Status GrowthJob::Validate() const {
    const std::size_t vertices = vertex_cages.size();
    if (positions_in.size() != 3 * vertices)
        return Error{"growth job: positions_in has " + std::to_string(positions_in.size()) +
                     " floats for " + std::to_string(vertices) + " vertices"};
    if (positions_out.size() != 3 * vertices)
        return Error{"growth job: positions_out has " + std::to_string(positions_out.size()) +
                     " floats for " + std::to_string(vertices) + " vertices"};
    if (cage_transforms.size() % growth_transform_floats != 0)
        return Error{"growth job: cage_transforms is not a multiple of 12 floats"};
    const std::size_t cages = cage_transforms.size() / growth_transform_floats;
    const bool normals = !normals_out.empty();
    if (normals) {
        if (normals_in.size() != 3 * vertices || normals_out.size() != 3 * vertices)
            return Error{"growth job: normals_in and normals_out need " +
                         std::to_string(3 * vertices) + " floats each"};
        if (cage_normal_transforms.size() != growth_normal_floats * cages)
            return Error{"growth job: cage_normal_transforms needs " +
                         std::to_string(growth_normal_floats * cages) + " floats"};
    }
    if (overlaps_partly(positions_in, positions_out) || overlaps_partly(normals_in, normals_out) ||
        overlaps_partly(positions_out, normals_out) || overlaps_partly(positions_in, normals_out) ||
        overlaps_partly(normals_in, positions_out))
        return Error{"growth job: outputs overlap inputs partly (only exact in-place is allowed)"};
    if (normals && positions_out.data() == normals_out.data())
        return Error{"growth job: positions_out and normals_out are the same array"};
    for (std::size_t v = 0; v < vertices; ++v)
        if (vertex_cages[v] != GrowthSchedule::no_cage && vertex_cages[v] >= cages)
            return Error{"growth job: vertex " + std::to_string(v) + " names cage " +
                         std::to_string(vertex_cages[v]) + " of " + std::to_string(cages)};
    return ok_status();
}

Status GrowthJob::Run() const {
    if (Status s = Validate(); !s) return s;
    const std::size_t vertices = vertex_cages.size();
    const bool normals = !normals_out.empty();
    const int thread_count = threads > 0 ? threads : omp_get_max_threads();
    const float* in = positions_in.data();
    const float* normal_in = normals ? normals_in.data() : nullptr;
    float* out = positions_out.data();
    float* normal_out = normals ? normals_out.data() : nullptr;
#pragma omp parallel for schedule(static) num_threads(thread_count)
    for (std::size_t v = 0; v < vertices; ++v) {
        const std::uint32_t c = vertex_cages[v];
        const float x = in[3 * v], y = in[3 * v + 1], z = in[3 * v + 2];
        if (c == GrowthSchedule::no_cage) {
            out[3 * v] = x;
            out[3 * v + 1] = y;
            out[3 * v + 2] = z;
            if (normals)
                for (int i = 0; i < 3; ++i)
                    normal_out[3 * v + i] = normal_in[3 * v + i];
            continue;
        }
        const float* A = cage_transforms.data() + growth_transform_floats * c;
        for (int i = 0; i < 3; ++i)
            out[3 * v + i] = A[4 * i] * x + A[4 * i + 1] * y + A[4 * i + 2] * z + A[4 * i + 3];
        if (!normals) continue;
        const float* N = cage_normal_transforms.data() + growth_normal_floats * c;
        const float nx = normal_in[3 * v], ny = normal_in[3 * v + 1], nz = normal_in[3 * v + 2];
        float n[3];
        for (int i = 0; i < 3; ++i)
            n[i] = N[3 * i] * nx + N[3 * i + 1] * ny + N[3 * i + 2] * nz;
        const float length = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        for (int i = 0; i < 3; ++i)
            normal_out[3 * v + i] = length > 0.0f ? n[i] / length : normal_in[3 * v + i];
    }
    return ok_status();
}

}  // namespace treecage
