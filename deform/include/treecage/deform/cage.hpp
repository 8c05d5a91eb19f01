#pragma once
// A cage is a closed triangle mesh around part of a tree whose vertices carry that part through
// mean value coordinates. Ours are oriented boxes, optionally cut into segments along their axis
// so that a branch can bend and not only shear: the box of the paper is one segment.

#include <cstdint>
#include <span>
#include <string>

#include <glm/vec3.hpp>

#include "treecage/model/result.hpp"

namespace treecage {

/// An oriented box: a right-handed orthonormal frame (axes[0] × axes[1] = axes[2]) and the box's
/// extent in it. A point p has frame coordinates c_i = (p − origin)·axes[i]; it is inside when
/// lower < c < upper component-wise.
struct OrientedBox {
    glm::vec3 origin{0.0f};  ///< frame origin: the branch's base (first skeleton point)
    /// axes[2] is the branch axis (skeleton base → tip); axes[0] is the direction in which the
    /// points spread most across that axis (PCA), axes[1] = axes[2] × axes[0].
    glm::vec3 axes[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    glm::vec3 lower{0.0f};  ///< smallest frame coordinates, margin included
    glm::vec3 upper{0.0f};  ///< largest frame coordinates, margin included

    /// Frame coordinates of a point.
    glm::vec3 to_frame(glm::vec3 point) const;
    /// World position of frame coordinates.
    glm::vec3 to_world(glm::vec3 frame_coordinates) const;
    /// (upper − lower) per axis.
    glm::vec3 extent() const { return upper - lower; }
    float volume() const;
};

/// The oriented bounding box of the points positions[subset[i]], its axis along
/// `axis_direction` (need not be unit length) through `axis_origin`, the two cross axes from a
/// principal component analysis of the points projected on the plane orthogonal to the axis.
/// When that projection is isotropic (a round branch) the first cross axis points at the
/// projected point farthest from the centroid, so the box still turns with the tree.
/// Every side is pushed out by `margin` × the box's longest extent, so every point lies strictly
/// inside. Errors (prefixed by `where`): an empty subset, a zero or non-finite axis, a margin
/// that is not positive and finite, non-finite points. Allocates nothing.
Result<OrientedBox> fit_oriented_box(std::span<const glm::vec3> positions,
                                     std::span<const std::uint32_t> subset, glm::vec3 axis_origin,
                                     glm::vec3 axis_direction, float margin,
                                     const std::string& where);

/// Vertices of a box cage cut into `segments` ≥ 1 slices along axes[2]: 4·(segments + 1).
std::size_t box_cage_vertex_count(int segments);
/// Triangles of that cage: 8·segments + 4 (two per side quad, two per end cap).
std::size_t box_cage_triangle_count(int segments);

/// Writes the box's cage mesh: ring k (k = 0..segments, base to tip along axes[2]) holds
/// vertices 4k..4k+3, the corners (lower.x, lower.y), (upper.x, lower.y), (upper.x, upper.y),
/// (lower.x, upper.y) in frame coordinates. Triangles are counter-clockwise seen from outside,
/// closed and 2-manifold (it passes validate_cage). vertices: box_cage_vertex_count × 3 floats,
/// triangles: box_cage_triangle_count × 3 indices, both allocated by the caller.
void box_cage_mesh(const OrientedBox& box, int segments, std::span<float> vertices,
                   std::span<std::uint32_t> triangles);

}  // namespace treecage
