#include "treecage/deform/cage_carrier.hpp"

#include <cassert>
#include <cmath>

#include <Eigen/Dense>

#include "treecage/deform/mean_value_coordinates.hpp"

namespace treecage {
namespace {

glm::vec3 load(std::span<const float> positions, std::size_t vertex) {
    return {positions[3 * vertex], positions[3 * vertex + 1], positions[3 * vertex + 2]};
}

void store(std::span<float> positions, std::size_t vertex, glm::vec3 p) {
    positions[3 * vertex] = p.x;
    positions[3 * vertex + 1] = p.y;
    positions[3 * vertex + 2] = p.z;
}

// The similarity s·R that best maps the rest points onto the carried ones (Umeyama 1991),
// both taken about their centroids. Fixed-size Eigen types: no allocation.
void fit_similarity(std::span<const glm::vec3> rest, std::span<const glm::vec3> carried,
                    glm::mat3& rotation, float& scale) {
    const std::size_t n = rest.size();
    Eigen::Vector3d rest_centre = Eigen::Vector3d::Zero(), carried_centre = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < n; ++i) {
        rest_centre += Eigen::Vector3d(rest[i].x, rest[i].y, rest[i].z);
        carried_centre += Eigen::Vector3d(carried[i].x, carried[i].y, carried[i].z);
    }
    rest_centre /= static_cast<double>(n);
    carried_centre /= static_cast<double>(n);
    Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
    double rest_variance = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        const Eigen::Vector3d r = Eigen::Vector3d(rest[i].x, rest[i].y, rest[i].z) - rest_centre;
        const Eigen::Vector3d c =
            Eigen::Vector3d(carried[i].x, carried[i].y, carried[i].z) - carried_centre;
        covariance += c * r.transpose();
        rest_variance += r.squaredNorm();
    }
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(covariance,
                                                Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Vector3d sign(1.0, 1.0, 1.0);
    if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0) sign.z() = -1.0;
    const Eigen::Matrix3d r = svd.matrixU() * sign.asDiagonal() * svd.matrixV().transpose();
    for (int column = 0; column < 3; ++column)
        for (int row = 0; row < 3; ++row)
            rotation[column][row] = static_cast<float>(r(row, column));
    scale = rest_variance > 0.0 ? static_cast<float>(svd.singularValues().dot(sign) / rest_variance)
                                : 1.0f;
}

}  // namespace

Result<CageCarrier> CageCarrier::build(const CageRig& rig, const Binding& binding, CarryMode mode) {
    if (rig.cages.size() != binding.cage_count() || rig.vertex_count() != binding.control_count())
        return Error{"cage carrier: the rig (" + std::to_string(rig.cages.size()) + " cages, " +
                     std::to_string(rig.vertex_count()) +
                     " vertices) is not the one the binding was built from"};
    CageCarrier carrier;
    carrier.binding_ = &binding;
    carrier.mode_ = mode;
    carrier.rest_ = rig.rest_vertices;
    carrier.anchor_offsets_.push_back(0);
    for (std::size_t c = 0; c < rig.cages.size(); ++c) {
        const Cage& cage = rig.cages[c];
        CarriedFrame frame;
        frame.anchor = frame.rest_anchor = cage.box.origin;
        carrier.frames_rest_.push_back(frame);
        if (cage.parent >= 0) {
            const auto parent = static_cast<std::size_t>(cage.parent);
            const float base[3] = {cage.box.origin.x, cage.box.origin.y, cage.box.origin.z};
            std::vector<float> weights(rig.cages[parent].vertex_count);
            mean_value_coordinates(base, rig.cage_vertices(parent), rig.cages[parent].triangles,
                                   weights, 1);
            carrier.anchor_weights_.insert(carrier.anchor_weights_.end(), weights.begin(),
                                           weights.end());
        }
        carrier.anchor_offsets_.push_back(
            static_cast<std::uint32_t>(carrier.anchor_weights_.size()));
    }
    return carrier;
}

void CageCarrier::carry(std::span<const float> offsets, std::span<float> cage_positions,
                        std::span<CarriedFrame> frames) const {
    assert(offsets.size() == rest_.size() && cage_positions.size() == rest_.size());
    assert(frames.empty() || frames.size() == cage_count());
    if (mode_ == CarryMode::linear) {
        cage_positions_from_controls(*binding_, offsets, cage_positions);
        for (std::size_t c = 0; c < frames.size(); ++c)
            frames[c] = frames_rest_[c];
        return;
    }
    const std::span<const BoundCage> cages = binding_->cages();
    // A box has 8 vertices, a subdivided one 4·(S+1) <= 260: the fit's points fit on the stack.
    constexpr std::size_t max_cage_vertices = 4 * 65;
    glm::vec3 rest_points[max_cage_vertices], carried_points[max_cage_vertices];
    for (std::size_t c = 0; c < cages.size(); ++c) {
        const BoundCage& cage = cages[c];
        const std::size_t first = cage.first_control;
        if (cage.parent < 0) {
            for (std::size_t k = 0; k < cage.vertex_count; ++k)
                store(cage_positions, first + k, load(rest_, first + k) + load(offsets, first + k));
            if (!frames.empty()) frames[c] = frames_rest_[c];
            continue;
        }
        const BoundCage& parent = cages[static_cast<std::size_t>(cage.parent)];
        const std::span<const float> carry = binding_->carry_weights(c);
        assert(cage.vertex_count <= max_cage_vertices);
        // The parent's MVC field, in displacement form so that the rest pose is exact.
        auto carried_displacement = [&](std::span<const float> weights) {
            glm::dvec3 d(0.0);
            for (std::size_t j = 0; j < parent.vertex_count; ++j) {
                const std::size_t p = parent.first_control + j;
                d += double(weights[j]) * glm::dvec3(load(cage_positions, p) - load(rest_, p));
            }
            return glm::vec3(d);
        };
        for (std::size_t k = 0; k < cage.vertex_count; ++k) {
            rest_points[k] = load(rest_, first + k);
            carried_points[k] = rest_points[k] + carried_displacement(carry.subspan(
                                                     k * parent.vertex_count, parent.vertex_count));
        }
        CarriedFrame frame = frames_rest_[c];
        frame.anchor += carried_displacement(
            std::span<const float>(anchor_weights_)
                .subspan(anchor_offsets_[c], anchor_offsets_[c + 1] - anchor_offsets_[c]));
        fit_similarity({rest_points, cage.vertex_count}, {carried_points, cage.vertex_count},
                       frame.rotation, frame.scale);
        for (std::size_t k = 0; k < cage.vertex_count; ++k) {
            const glm::vec3 local = rest_points[k] - frame.rest_anchor + load(offsets, first + k);
            store(cage_positions, first + k, frame.anchor + frame.scale * (frame.rotation * local));
        }
        if (!frames.empty()) frames[c] = frame;
    }
}

void CageCarrier::controls(std::span<const float> offsets, std::span<float> scratch,
                           std::span<float> controls) const {
    carry(offsets, scratch);
    controls_from_cage_positions(*binding_, scratch, controls);
}

}  // namespace treecage
