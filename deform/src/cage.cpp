#include "treecage/deform/cage.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <sstream>

#include <glm/geometric.hpp>
#include <glm/vec2.hpp>

namespace treecage {
namespace {

using dvec3 = glm::dvec3;

bool finite(glm::vec3 v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

template <class... Parts>
Error error(const std::string& where, const Parts&... parts) {
    std::ostringstream out;
    out << where << ": ";
    (out << ... << parts);
    return Error{out.str()};
}

// Any unit vector orthogonal to the unit vector `axis`. Only the PCA's result must turn with the
// tree, not this helper basis, so a fixed choice of world axis is fine.
dvec3 orthogonal_unit(dvec3 axis) {
    const dvec3 helper = std::abs(axis.x) < 0.6 ? dvec3(1, 0, 0) : dvec3(0, 1, 0);
    return glm::normalize(glm::cross(axis, helper));
}

}  // namespace

glm::vec3 OrientedBox::to_frame(glm::vec3 point) const {
    const glm::vec3 d = point - origin;
    return {glm::dot(d, axes[0]), glm::dot(d, axes[1]), glm::dot(d, axes[2])};
}

glm::vec3 OrientedBox::to_world(glm::vec3 c) const {
    return origin + c.x * axes[0] + c.y * axes[1] + c.z * axes[2];
}

float OrientedBox::volume() const {
    const glm::vec3 e = extent();
    return e.x * e.y * e.z;
}

Result<OrientedBox> fit_oriented_box(std::span<const glm::vec3> positions,
                                     std::span<const std::uint32_t> subset, glm::vec3 axis_origin,
                                     glm::vec3 axis_direction, float margin,
                                     const std::string& where) {
    if (subset.empty()) return error(where, "no vertices to bound");
    if (!std::isfinite(margin) || margin <= 0.0f)
        return error(where, "cage margin ", margin, " must be positive and finite");
    if (!finite(axis_origin) || !finite(axis_direction))
        return error(where, "the branch axis is NaN or infinite");
    const double axis_length = glm::length(dvec3(axis_direction));
    if (!(axis_length > 0.0)) return error(where, "the branch axis has zero length");
    const dvec3 axis = dvec3(axis_direction) / axis_length;
    const dvec3 base = dvec3(axis_origin);

    // Cross-axis coordinates in a helper basis (b1, b2); double, because a million points of
    // similar value would lose the covariance's small eigenvalue gap in float.
    const dvec3 b1 = orthogonal_unit(axis);
    const dvec3 b2 = glm::cross(axis, b1);
    glm::dvec2 mean(0.0);
    for (std::uint32_t i : subset) {
        assert(i < positions.size());
        if (!finite(positions[i])) return error(where, "vertex ", i, " is NaN or infinite");
        const dvec3 d = dvec3(positions[i]) - base;
        mean += glm::dvec2(glm::dot(d, b1), glm::dot(d, b2));
    }
    mean /= static_cast<double>(subset.size());
    double cxx = 0.0, cxy = 0.0, cyy = 0.0;
    for (std::uint32_t i : subset) {
        const dvec3 d = dvec3(positions[i]) - base;
        const glm::dvec2 q = glm::dvec2(glm::dot(d, b1), glm::dot(d, b2)) - mean;
        cxx += q.x * q.x;
        cxy += q.x * q.y;
        cyy += q.y * q.y;
    }
    const double trace = cxx + cyy;
    const double gap = std::sqrt((cxx - cyy) * (cxx - cyy) + 4.0 * cxy * cxy);
    glm::dvec2 major(1.0, 0.0);
    if (trace > 0.0 && gap > 1e-3 * trace) {
        const double angle = 0.5 * std::atan2(2.0 * cxy, cxx - cyy);
        major = {std::cos(angle), std::sin(angle)};
        // An eigenvector's sign is arbitrary; fix it by the skew so the frame is reproducible.
        double skew = 0.0;
        for (std::uint32_t i : subset) {
            const dvec3 d = dvec3(positions[i]) - base;
            const double s = glm::dot(glm::dvec2(glm::dot(d, b1), glm::dot(d, b2)) - mean, major);
            skew += s * s * s;
        }
        if (skew < 0.0) major = -major;
    } else if (trace > 0.0) {
        // Isotropic spread: any cross direction is a principal one. The farthest projected point
        // is a choice that rotates with the points (ties break by the lowest index).
        double farthest = -1.0;
        for (std::uint32_t i : subset) {
            const dvec3 d = dvec3(positions[i]) - base;
            const glm::dvec2 q = glm::dvec2(glm::dot(d, b1), glm::dot(d, b2)) - mean;
            const double r = glm::dot(q, q);
            if (r > farthest) {
                farthest = r;
                major = q;
            }
        }
        major = glm::normalize(major);
    }
    const dvec3 u = glm::normalize(major.x * b1 + major.y * b2);
    const dvec3 v = glm::cross(axis, u);

    dvec3 lower(std::numeric_limits<double>::max());
    dvec3 upper(std::numeric_limits<double>::lowest());
    for (std::uint32_t i : subset) {
        const dvec3 d = dvec3(positions[i]) - base;
        const dvec3 c(glm::dot(d, u), glm::dot(d, v), glm::dot(d, axis));
        lower = glm::min(lower, c);
        upper = glm::max(upper, c);
    }
    const dvec3 extent = upper - lower;
    const double pad = static_cast<double>(margin) * std::max({extent.x, extent.y, extent.z});
    // The margin is relative to the box, so points that all sit in one spot have no box.
    if (!(pad > 0.0)) return error(where, "the vertices to bound all lie at one point");

    OrientedBox box;
    box.origin = axis_origin;
    box.axes[0] = glm::vec3(u);
    box.axes[1] = glm::vec3(v);
    box.axes[2] = glm::vec3(axis);
    box.lower = glm::vec3(lower - pad);
    box.upper = glm::vec3(upper + pad);
    return box;
}

std::size_t box_cage_vertex_count(int segments) {
    assert(segments >= 1);
    return 4 * static_cast<std::size_t>(segments + 1);
}

std::size_t box_cage_triangle_count(int segments) {
    assert(segments >= 1);
    return 8 * static_cast<std::size_t>(segments) + 4;
}

void box_cage_mesh(const OrientedBox& box, int segments, std::span<float> vertices,
                   std::span<std::uint32_t> triangles) {
    assert(vertices.size() == 3 * box_cage_vertex_count(segments));
    assert(triangles.size() == 3 * box_cage_triangle_count(segments));
    const double corner_x[4] = {box.lower.x, box.upper.x, box.upper.x, box.lower.x};
    const double corner_y[4] = {box.lower.y, box.lower.y, box.upper.y, box.upper.y};
    const dvec3 origin(box.origin), ax(box.axes[0]), ay(box.axes[1]), az(box.axes[2]);
    for (int ring = 0; ring <= segments; ++ring) {
        const double t = static_cast<double>(ring) / static_cast<double>(segments);
        const double z = ring == segments
                             ? double(box.upper.z)
                             : double(box.lower.z) + t * double(box.upper.z - box.lower.z);
        for (int j = 0; j < 4; ++j) {
            const dvec3 p = origin + corner_x[j] * ax + corner_y[j] * ay + z * az;
            const std::size_t k = 3 * (4 * static_cast<std::size_t>(ring) + j);
            vertices[k + 0] = static_cast<float>(p.x);
            vertices[k + 1] = static_cast<float>(p.y);
            vertices[k + 2] = static_cast<float>(p.z);
        }
    }
    // Corners run counter-clockwise seen from the tip (+axes[2]) because the frame is
    // right-handed; so the base cap is wound backwards and the tip cap forwards.
    std::size_t t = 0;
    auto triangle = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
        triangles[t++] = a;
        triangles[t++] = b;
        triangles[t++] = c;
    };
    triangle(0, 2, 1);
    triangle(0, 3, 2);
    const auto top = static_cast<std::uint32_t>(4 * segments);
    triangle(top + 0, top + 1, top + 2);
    triangle(top + 0, top + 2, top + 3);
    for (int ring = 0; ring < segments; ++ring) {
        const auto lo = static_cast<std::uint32_t>(4 * ring);
        const std::uint32_t hi = lo + 4;
        for (std::uint32_t j = 0; j < 4; ++j) {
            const std::uint32_t next = (j + 1) % 4;
            triangle(lo + j, lo + next, hi + next);
            triangle(lo + j, hi + next, hi + j);
        }
    }
    assert(t == triangles.size());
}

}  // namespace treecage
