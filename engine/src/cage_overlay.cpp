#include "treecage/engine/cage_overlay.hpp"

#include <algorithm>
#include <set>
#include <utility>

#include <glm/common.hpp>

namespace treecage {

std::vector<LineSet> cage_line_sets(const CageRig& rig, std::span<const float> cage_positions) {
    static const glm::vec3 level_colours[] = {
        {1.00f, 0.72f, 0.10f}, {0.10f, 0.85f, 0.95f}, {0.95f, 0.25f, 0.85f}, {0.85f, 0.85f, 0.85f}};
    int deepest = 0;
    for (const Cage& cage : rig.cages)
        deepest = std::max(deepest, cage.level);
    std::vector<LineSet> sets(static_cast<std::size_t>(deepest) + 1);
    for (std::size_t level = 0; level < sets.size(); ++level) {
        sets[level].colour = level_colours[std::min<std::size_t>(level, 3)];
        sets[level].width_pixels = level == 0 ? 2.0f : 1.25f;
        sets[level].occluded_opacity = 0.5f;
    }
    for (const Cage& cage : rig.cages) {
        LineSet& set = sets[static_cast<std::size_t>(cage.level)];
        const auto base = static_cast<std::uint32_t>(set.positions.size());
        for (std::uint32_t k = 0; k < cage.vertex_count; ++k) {
            const std::size_t at = 3 * std::size_t{cage.first_vertex + k};
            set.positions.emplace_back(cage_positions[at], cage_positions[at + 1],
                                       cage_positions[at + 2]);
        }
        std::set<std::pair<std::uint32_t, std::uint32_t>> edges;
        for (std::size_t t = 0; t + 2 < cage.triangles.size(); t += 3)
            for (int e = 0; e < 3; ++e) {
                std::uint32_t a = cage.triangles[t + static_cast<std::size_t>(e)];
                std::uint32_t b = cage.triangles[t + static_cast<std::size_t>((e + 1) % 3)];
                if (a > b) std::swap(a, b);
                edges.insert({a, b});
            }
        // A box's faces are split into triangles; their diagonals are not cage edges a user
        // thinks of. Keep an edge only if it is axis-aligned in the cage's rest frame.
        const std::span<const float> rest =
            rig.cage_vertices(static_cast<std::size_t>(&cage - rig.cages.data()));
        auto rest_frame = [&](std::uint32_t k) {
            return cage.box.to_frame({rest[3 * k], rest[3 * k + 1], rest[3 * k + 2]});
        };
        for (const auto& [a, b] : edges) {
            const glm::vec3 d = glm::abs(rest_frame(a) - rest_frame(b));
            const float tolerance = 1e-4f * (d.x + d.y + d.z);
            if (int(d.x > tolerance) + int(d.y > tolerance) + int(d.z > tolerance) != 1) continue;
            set.segments.push_back(base + a);
            set.segments.push_back(base + b);
        }
    }
    return sets;
}

}  // namespace treecage
