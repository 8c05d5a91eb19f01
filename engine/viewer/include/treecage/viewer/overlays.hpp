#pragma once
// Lines drawn over the tree: the cages' edges coloured by level, and the branch skeletons.
// Built once per tree; filling a frame's lines reuses the caller's vectors (no allocation once
// they have grown to size).

#include <cstdint>
#include <span>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/cage_rig.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// sRGB colour of a cage level: the root amber, level 1 cyan, level 2 magenta, then lighter.
glm::vec3 cage_level_colour(int level);

/// Every cage edge once (from the cage triangles), with its level.
class CageWireframe {
public:
    explicit CageWireframe(const CageRig& rig);

    /// Appends 2 points and 2 colours per edge, for cage vertex positions `cage_positions`
    /// (#K×3, the rig's flat layout). Cages deeper than `max_level` are left out.
    void append_lines(std::span<const float> cage_positions, int max_level,
                      std::vector<glm::vec3>& positions, std::vector<glm::vec3>& colours) const;

private:
    std::vector<std::uint32_t> edges_;  // pairs of flat cage vertex indices
    std::vector<int> edge_levels_;
};

/// The branches' skeleton polylines, carried by the deformation: every skeleton point keeps
/// its rest offset from the nearest vertex of its own branch (branches without vertices keep
/// their rest skeleton).
class SkeletonOverlay {
public:
    explicit SkeletonOverlay(const TreeModel& model);

    /// Appends 2 points and 2 colours per skeleton segment, for mesh positions `positions`
    /// (#V×3, deformed or at rest).
    void append_lines(std::span<const float> positions, std::vector<glm::vec3>& out_positions,
                      std::vector<glm::vec3>& out_colours) const;

private:
    struct Point {
        glm::vec3 rest{0.0f};
        glm::vec3 offset{0.0f};  // from the anchor vertex
        std::int64_t anchor = -1;
    };
    std::vector<Point> points_;
    std::vector<std::uint32_t> segments_;  // pairs of indices into points_
};

}  // namespace treecage
