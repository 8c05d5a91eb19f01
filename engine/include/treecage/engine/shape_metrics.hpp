#pragma once
// How well a deformation keeps the shape of a branch: the paper's claim that local cages
// "preserve local details", made a number.

#include <span>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/model/tree_model.hpp"

namespace treecage {

/// RMS distance of `deformed` from the best-fitting similarity transform (rotation, uniform
/// scale, translation; Umeyama 1991) of `rest`: 0 when the points moved rigidly or were scaled
/// uniformly. Both #N points, N >= 1; metres.
double similarity_fit_rms(std::span<const glm::vec3> rest, std::span<const glm::vec3> deformed);

/// Per second-order branch (with its sub-branches and leaves): similarity_fit_rms of its
/// vertices divided by the branch's skeleton length. deformed_positions: #V, the deformed mesh.
/// Order of the result: the tree's order-2 branches in index order.
struct BranchShapeError {
    std::uint32_t branch = 0;
    double relative_rms = 0.0;
};
std::vector<BranchShapeError> limb_shape_errors(const TreeModel& model,
                                                std::span<const glm::vec3> deformed_positions);

}  // namespace treecage
