#include "treecage/model/tree_model.hpp"

#include <algorithm>
#include <cmath>

#include <glm/geometric.hpp>

namespace treecage {

BranchVertices branch_vertices(const TreeModel& model) {
    BranchVertices result;
    result.offsets.assign(model.branches.size() + 1, 0);
    for (std::uint32_t id : model.mesh.branch_ids)
        ++result.offsets[id + 1];
    for (std::size_t b = 0; b < model.branches.size(); ++b)
        result.offsets[b + 1] += result.offsets[b];
    result.vertices.resize(model.mesh.branch_ids.size());
    std::vector<std::uint32_t> cursor(result.offsets.begin(), result.offsets.end() - 1);
    for (std::uint32_t v = 0; v < model.mesh.branch_ids.size(); ++v)
        result.vertices[cursor[model.mesh.branch_ids[v]]++] = v;
    return result;
}

float skeleton_length(std::span<const SkeletonPoint> skeleton) {
    float length = 0.0f;
    for (std::size_t i = 1; i < skeleton.size(); ++i)
        length += glm::distance(skeleton[i - 1].position, skeleton[i].position);
    return length;
}

SkeletonPoint skeleton_point_at(std::span<const SkeletonPoint> skeleton, float t) {
    if (skeleton.empty()) return {};
    if (skeleton.size() == 1) return skeleton.front();
    const float target = std::clamp(t, 0.0f, 1.0f) * skeleton_length(skeleton);
    float walked = 0.0f;
    for (std::size_t i = 1; i < skeleton.size(); ++i) {
        const float segment = glm::distance(skeleton[i - 1].position, skeleton[i].position);
        if (walked + segment >= target && segment > 0.0f) {
            const float s = std::clamp((target - walked) / segment, 0.0f, 1.0f);
            return {glm::mix(skeleton[i - 1].position, skeleton[i].position, s),
                    skeleton[i - 1].radius + s * (skeleton[i].radius - skeleton[i - 1].radius)};
        }
        walked += segment;
    }
    return skeleton.back();
}

Bounds mesh_bounds(const Mesh& mesh) {
    if (mesh.positions.empty()) return {};
    Bounds b{mesh.positions.front(), mesh.positions.front()};
    for (const glm::vec3& p : mesh.positions) {
        b.min = glm::min(b.min, p);
        b.max = glm::max(b.max, p);
    }
    return b;
}

float tree_height(const TreeModel& model) {
    return mesh_bounds(model.mesh).extent().y;
}

void compute_vertex_normals(Mesh& mesh) {
    std::vector<glm::vec3> sum(mesh.positions.size(), glm::vec3(0.0f));
    for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
        const std::uint32_t a = mesh.indices[t], b = mesh.indices[t + 1], c = mesh.indices[t + 2];
        const glm::vec3 n = glm::cross(mesh.positions[b] - mesh.positions[a],
                                       mesh.positions[c] - mesh.positions[a]);
        sum[a] += n;
        sum[b] += n;
        sum[c] += n;
    }
    mesh.normals.resize(mesh.positions.size());
    for (std::size_t v = 0; v < sum.size(); ++v) {
        const float len = glm::length(sum[v]);
        mesh.normals[v] = len > 0.0f ? sum[v] / len : glm::vec3(0.0f, 1.0f, 0.0f);
    }
}

}  // namespace treecage
