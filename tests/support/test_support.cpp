#include "test_support.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <numbers>

#include <glm/geometric.hpp>

namespace treecage::test {

ScratchDir::ScratchDir(const std::string& name) {
    path_ = std::filesystem::temp_directory_path() /
            ("treecage-" + name + "-" + std::to_string(::getpid()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
}

ScratchDir::~ScratchDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
}

std::uint32_t add_tube_branch(TreeModel& model, glm::vec3 base, glm::vec3 tip, float base_radius,
                              float tip_radius, std::int32_t parent, float attach_parameter,
                              int sides, int rings) {
    const auto branch_id = static_cast<std::uint32_t>(model.branches.size());
    Branch branch;
    branch.name = "branch_" + std::to_string(branch_id);
    branch.parent = parent;
    branch.order = parent < 0 ? 1 : model.branches[parent].order + 1;
    branch.attach_parameter = attach_parameter;
    branch.skeleton = {{base, base_radius}, {tip, tip_radius}};
    model.branches.push_back(branch);

    Mesh& mesh = model.mesh;
    const glm::vec3 axis = glm::normalize(tip - base);
    const glm::vec3 helper = std::abs(axis.y) < 0.9f ? glm::vec3(0, 1, 0) : glm::vec3(1, 0, 0);
    const glm::vec3 u = glm::normalize(glm::cross(axis, helper));
    const glm::vec3 v = glm::cross(axis, u);
    const auto first = static_cast<std::uint32_t>(mesh.positions.size());
    auto push_vertex = [&](glm::vec3 p, glm::vec2 uv) {
        mesh.positions.push_back(p);
        mesh.uvs.push_back(uv);
        mesh.branch_ids.push_back(branch_id);
        mesh.materials.push_back(Material::bark);
    };
    for (int r = 0; r < rings; ++r) {
        const float t = static_cast<float>(r) / static_cast<float>(rings - 1);
        const glm::vec3 centre = glm::mix(base, tip, t);
        const float radius = base_radius + t * (tip_radius - base_radius);
        for (int s = 0; s < sides; ++s) {
            const float angle = 2.0f * std::numbers::pi_v<float> * static_cast<float>(s) /
                                static_cast<float>(sides);
            push_vertex(centre + radius * (std::cos(angle) * u + std::sin(angle) * v),
                        {static_cast<float>(s) / static_cast<float>(sides), t});
        }
    }
    const auto base_centre = static_cast<std::uint32_t>(mesh.positions.size());
    push_vertex(base, {0.5f, 0.0f});
    const auto tip_centre = static_cast<std::uint32_t>(mesh.positions.size());
    push_vertex(tip, {0.5f, 1.0f});
    auto ring_vertex = [&](int r, int s) {
        return first + static_cast<std::uint32_t>(r * sides + (s % sides));
    };
    for (int r = 0; r + 1 < rings; ++r)
        for (int s = 0; s < sides; ++s) {
            const std::array<std::uint32_t, 6> quad = {
                ring_vertex(r, s), ring_vertex(r, s + 1),     ring_vertex(r + 1, s + 1),
                ring_vertex(r, s), ring_vertex(r + 1, s + 1), ring_vertex(r + 1, s)};
            mesh.indices.insert(mesh.indices.end(), quad.begin(), quad.end());
        }
    for (int s = 0; s < sides; ++s) {
        mesh.indices.insert(mesh.indices.end(),
                            {base_centre, ring_vertex(0, s + 1), ring_vertex(0, s)});
        mesh.indices.insert(mesh.indices.end(),
                            {tip_centre, ring_vertex(rings - 1, s), ring_vertex(rings - 1, s + 1)});
    }
    compute_vertex_normals(mesh);
    return branch_id;
}

TreeModel small_tree() {
    TreeModel model;
    add_tube_branch(model, {0, 0, 0}, {0, 3, 0}, 0.2f, 0.12f, Branch::no_parent, 0.0f);
    const std::uint32_t limb =
        add_tube_branch(model, {0, 1.5f, 0}, {1.2f, 2.4f, 0}, 0.08f, 0.04f, 0, 0.5f);
    add_tube_branch(model, {0, 2.4f, 0}, {-0.9f, 3.2f, 0.3f}, 0.07f, 0.03f, 0, 0.8f);
    add_tube_branch(model, {0.6f, 1.95f, 0}, {0.8f, 2.5f, 0.4f}, 0.03f, 0.015f,
                    static_cast<std::int32_t>(limb), 0.5f);
    return model;
}

CommandResult run_command(const std::string& command_line) {
    CommandResult result;
    FILE* pipe = ::popen((command_line + " 2>&1").c_str(), "r");
    if (!pipe) return result;
    std::array<char, 4096> buffer;
    std::size_t got;
    while ((got = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0)
        result.output.append(buffer.data(), got);
    const int status = ::pclose(pipe);
    result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return result;
}

}  // namespace treecage::test
