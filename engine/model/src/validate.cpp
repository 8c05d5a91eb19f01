#include "treecage/model/validate.hpp"

#include <cmath>
#include <sstream>

namespace treecage {
namespace {

bool finite(const glm::vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

template <class... Parts>
Status fail(const std::string& where, const Parts&... parts) {
    std::ostringstream out;
    out << where << ": ";
    (out << ... << parts);
    return Error{out.str()};
}

}  // namespace

Status validate(const TreeModel& model, const std::string& where) {
    const Mesh& mesh = model.mesh;
    const std::size_t vertex_count = mesh.positions.size();
    if (vertex_count == 0 || mesh.indices.empty()) return fail(where, "the mesh is empty");
    if (mesh.indices.size() % 3 != 0)
        return fail(where, "index count ", mesh.indices.size(), " is not a multiple of 3");
    auto check_size = [&](std::size_t size, const char* what) {
        return size == vertex_count
                   ? ok_status()
                   : fail(where, what, " has ", size, " entries for ", vertex_count, " vertices");
    };
    for (const Status& s :
         {check_size(mesh.normals.size(), "normals"), check_size(mesh.uvs.size(), "uvs"),
          check_size(mesh.branch_ids.size(), "branch ids"),
          check_size(mesh.materials.size(), "materials")})
        if (!s) return s;
    for (std::size_t v = 0; v < vertex_count; ++v) {
        if (!finite(mesh.positions[v]))
            return fail(where, "vertex ", v, " has a NaN or infinite coordinate");
        if (!finite(mesh.normals[v]))
            return fail(where, "normal of vertex ", v, " is NaN or infinite");
        if (!std::isfinite(mesh.uvs[v].x) || !std::isfinite(mesh.uvs[v].y))
            return fail(where, "uv of vertex ", v, " is NaN or infinite");
    }
    for (std::size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= vertex_count)
            return fail(where, "triangle ", i / 3, " uses vertex ", mesh.indices[i],
                        ", out of range (", vertex_count, " vertices)");

    const std::size_t branch_count = model.branches.size();
    if (branch_count == 0) return fail(where, "the tree has no branches");
    for (std::size_t v = 0; v < vertex_count; ++v)
        if (mesh.branch_ids[v] >= branch_count)
            return fail(where, "vertex ", v, " has no branch (branch id ", mesh.branch_ids[v],
                        ", the tree has ", branch_count, " branches)");

    for (std::size_t b = 0; b < branch_count; ++b) {
        const Branch& branch = model.branches[b];
        const std::string label =
            branch.name.empty() ? "branch " + std::to_string(b) : "branch '" + branch.name + "'";
        if (branch.parent == Branch::no_parent) {
            if (b != 0)
                return fail(where, label,
                            " has no parent, but only the trunk (branch 0) may be a root");
        } else if (branch.parent < 0 || static_cast<std::size_t>(branch.parent) >= branch_count) {
            return fail(where, label, " names parent ", branch.parent, ", which does not exist");
        }
        if (branch.skeleton.size() < 2)
            return fail(where, label, " has a skeleton of ", branch.skeleton.size(),
                        " points; it needs at least 2");
        for (std::size_t i = 0; i < branch.skeleton.size(); ++i) {
            const SkeletonPoint& p = branch.skeleton[i];
            if (!finite(p.position) || !std::isfinite(p.radius) || p.radius < 0.0f)
                return fail(where, label, " skeleton point ", i,
                            " is NaN, infinite or has a negative radius");
        }
        if (!std::isfinite(branch.attach_parameter) || branch.attach_parameter < 0.0f ||
            branch.attach_parameter > 1.0f)
            return fail(where, label, " attach parameter ", branch.attach_parameter,
                        " is outside [0,1]");
    }
    if (model.branches[0].parent != Branch::no_parent)
        return fail(where, "branch 0 must be the trunk (no parent); it names parent ",
                    model.branches[0].parent);

    // Cycles: walk up from every branch; a walk longer than the branch count loops.
    for (std::size_t b = 0; b < branch_count; ++b) {
        std::size_t steps = 0;
        for (std::int32_t at = static_cast<std::int32_t>(b); at != Branch::no_parent;
             at = model.branches[at].parent) {
            if (++steps > branch_count)
                return fail(where, "the parents of branch ", b, " form a cycle");
        }
    }
    for (std::size_t b = 1; b < branch_count; ++b) {
        const Branch& branch = model.branches[b];
        if (static_cast<std::size_t>(branch.parent) >= b)
            return fail(where, "branch ", b, " comes before its parent ", branch.parent,
                        "; branches must be listed parents first");
        if (branch.order != model.branches[branch.parent].order + 1)
            return fail(where, "branch ", b, " has order ", branch.order,
                        " but its parent has order ", model.branches[branch.parent].order);
    }
    if (model.branches[0].order != 1)
        return fail(where, "the trunk must have order 1, not ", model.branches[0].order);
    return ok_status();
}

}  // namespace treecage
