#include "treecage/engine/shape_metrics.hpp"

#include <cassert>
#include <cmath>

#include <Eigen/Geometry>

namespace treecage {

double similarity_fit_rms(std::span<const glm::vec3> rest, std::span<const glm::vec3> deformed) {
    assert(rest.size() == deformed.size() && !rest.empty());
    const auto n = static_cast<Eigen::Index>(rest.size());
    Eigen::Matrix3Xd from(3, n), to(3, n);
    for (Eigen::Index i = 0; i < n; ++i) {
        const glm::vec3& a = rest[static_cast<std::size_t>(i)];
        const glm::vec3& b = deformed[static_cast<std::size_t>(i)];
        from.col(i) << a.x, a.y, a.z;
        to.col(i) << b.x, b.y, b.z;
    }
    const Eigen::Matrix4d transform = Eigen::umeyama(from, to, /*with_scaling=*/true);
    const Eigen::Matrix3Xd fitted =
        (transform.topLeftCorner<3, 3>() * from).colwise() + transform.topRightCorner<3, 1>();
    return std::sqrt((fitted - to).colwise().squaredNorm().mean());
}

std::vector<BranchShapeError> limb_shape_errors(const TreeModel& model,
                                                std::span<const glm::vec3> deformed_positions) {
    // The limb each branch belongs to: itself for order 2, its order-2 ancestor deeper down.
    const std::size_t branch_count = model.branches.size();
    std::vector<std::int32_t> limb_of(branch_count, -1);
    for (std::size_t b = 0; b < branch_count; ++b) {
        const Branch& branch = model.branches[b];
        if (branch.order == 2)
            limb_of[b] = static_cast<std::int32_t>(b);
        else if (branch.order > 2)
            limb_of[b] = limb_of[static_cast<std::size_t>(branch.parent)];
    }
    std::vector<std::vector<glm::vec3>> rest(branch_count), deformed(branch_count);
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        const std::int32_t limb = limb_of[model.mesh.branch_ids[v]];
        if (limb < 0) continue;
        rest[static_cast<std::size_t>(limb)].push_back(model.mesh.positions[v]);
        deformed[static_cast<std::size_t>(limb)].push_back(deformed_positions[v]);
    }
    std::vector<BranchShapeError> errors;
    for (std::size_t b = 0; b < branch_count; ++b) {
        if (model.branches[b].order != 2 || rest[b].empty()) continue;
        const double length = skeleton_length(model.branches[b].skeleton);
        errors.push_back(
            {static_cast<std::uint32_t>(b), similarity_fit_rms(rest[b], deformed[b]) / length});
    }
    return errors;
}

}  // namespace treecage
