#include "treecage/viewer/overlays.hpp"

#include <algorithm>
#include <limits>
#include <utility>

#include <glm/geometric.hpp>

namespace treecage {
namespace {

glm::vec3 at(std::span<const float> xyz, std::size_t index) {
    return {xyz[3 * index], xyz[3 * index + 1], xyz[3 * index + 2]};
}

}  // namespace

glm::vec3 cage_level_colour(int level) {
    const glm::vec3 base[] = {{1.0f, 0.78f, 0.10f}, {0.10f, 0.85f, 0.95f}, {0.95f, 0.20f, 0.85f}};
    if (level < 3) return base[std::max(level, 0)];
    const float lighten = std::min(0.2f * static_cast<float>(level - 2), 0.8f);
    return base[2] + lighten * (glm::vec3(1.0f) - base[2]);
}

CageWireframe::CageWireframe(const CageRig& rig) {
    // Every triangle edge once, without the diagonals that split a flat quad: an edge whose two
    // triangles face the same way (at rest) and that is the longest side of both is a quad's
    // diagonal, not an edge of the box (ring edges between flat segments are kept).
    struct Edge {
        std::uint32_t a, b;
        glm::vec3 normal;
        bool longest;
        bool operator<(const Edge& other) const { return a != other.a ? a < other.a : b < other.b; }
    };
    std::vector<Edge> edges;
    for (std::size_t c = 0; c < rig.cages.size(); ++c) {
        const Cage& cage = rig.cages[c];
        const std::span<const float> rest = rig.cage_vertices(c);
        edges.clear();
        for (std::size_t t = 0; t + 2 < cage.triangles.size(); t += 3) {
            const std::uint32_t* corner = &cage.triangles[t];
            if (std::max({corner[0], corner[1], corner[2]}) >= cage.vertex_count) continue;
            const glm::vec3 p0 = at(rest, corner[0]), p1 = at(rest, corner[1]),
                            p2 = at(rest, corner[2]);
            const glm::vec3 n = glm::cross(p1 - p0, p2 - p0);
            const float length = glm::length(n);
            const glm::vec3 normal = length > 0.0f ? n / length : glm::vec3(0.0f);
            const float lengths[3] = {glm::length(p1 - p0), glm::length(p2 - p1),
                                      glm::length(p0 - p2)};
            const float longest = std::max({lengths[0], lengths[1], lengths[2]});
            for (int e = 0; e < 3; ++e) {
                std::uint32_t a = corner[e], b = corner[(e + 1) % 3];
                if (a > b) std::swap(a, b);
                edges.push_back({a, b, normal, lengths[e] == longest});
            }
        }
        std::sort(edges.begin(), edges.end());
        for (std::size_t i = 0; i < edges.size();) {
            std::size_t j = i + 1;
            while (j < edges.size() && edges[j].a == edges[i].a && edges[j].b == edges[i].b)
                ++j;
            const bool diagonal = j - i == 2 && edges[i].longest && edges[i + 1].longest &&
                                  glm::dot(edges[i].normal, edges[i + 1].normal) > 0.999f;
            if (!diagonal) {
                edges_.push_back(cage.first_vertex + edges[i].a);
                edges_.push_back(cage.first_vertex + edges[i].b);
                edge_levels_.push_back(cage.level);
            }
            i = j;
        }
    }
}

void CageWireframe::append_lines(std::span<const float> cage_positions, int max_level,
                                 std::vector<glm::vec3>& positions,
                                 std::vector<glm::vec3>& colours) const {
    for (std::size_t e = 0; e < edge_levels_.size(); ++e) {
        if (edge_levels_[e] > max_level) continue;
        const std::size_t a = edges_[2 * e], b = edges_[2 * e + 1];
        if (3 * std::max(a, b) + 2 >= cage_positions.size()) continue;
        positions.push_back(at(cage_positions, a));
        positions.push_back(at(cage_positions, b));
        const glm::vec3 colour = cage_level_colour(edge_levels_[e]);
        colours.push_back(colour);
        colours.push_back(colour);
    }
}

SkeletonOverlay::SkeletonOverlay(const TreeModel& model) {
    const BranchVertices own = branch_vertices(model);
    for (std::size_t b = 0; b < model.branches.size(); ++b) {
        const std::span<const std::uint32_t> vertices = own.of(b);
        const std::size_t first = points_.size();
        for (const SkeletonPoint& skeleton_point : model.branches[b].skeleton) {
            Point point;
            point.rest = skeleton_point.position;
            float best = std::numeric_limits<float>::infinity();
            for (std::uint32_t v : vertices) {
                const glm::vec3 d = model.mesh.positions[v] - point.rest;
                const float distance = d.x * d.x + d.y * d.y + d.z * d.z;
                if (distance < best) {
                    best = distance;
                    point.anchor = v;
                    point.offset = -d;
                }
            }
            points_.push_back(point);
        }
        for (std::size_t p = first; p + 1 < points_.size(); ++p) {
            segments_.push_back(static_cast<std::uint32_t>(p));
            segments_.push_back(static_cast<std::uint32_t>(p + 1));
        }
    }
}

void SkeletonOverlay::append_lines(std::span<const float> positions,
                                   std::vector<glm::vec3>& out_positions,
                                   std::vector<glm::vec3>& out_colours) const {
    const auto carried = [&](const Point& point) {
        if (point.anchor < 0 || 3 * static_cast<std::size_t>(point.anchor) + 2 >= positions.size())
            return point.rest;
        return at(positions, static_cast<std::size_t>(point.anchor)) + point.offset;
    };
    const glm::vec3 colour{0.95f, 0.95f, 0.95f};
    for (std::size_t s = 0; s + 1 < segments_.size(); s += 2) {
        out_positions.push_back(carried(points_[segments_[s]]));
        out_positions.push_back(carried(points_[segments_[s + 1]]));
        out_colours.push_back(colour);
        out_colours.push_back(colour);
    }
}

}  // namespace treecage
