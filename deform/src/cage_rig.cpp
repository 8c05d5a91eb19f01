#include "treecage/deform/cage_rig.hpp"

#include <cassert>
#include <cmath>
#include <sstream>

#include <glm/geometric.hpp>

#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

template <class... Parts>
Error error(const Parts&... parts) {
    std::ostringstream out;
    out << "cage rig: ";
    (out << ... << parts);
    return Error{out.str()};
}

std::string branch_label(const TreeModel& model, std::uint32_t b) {
    const std::string& name = model.branches[b].name;
    return name.empty() ? "branch " + std::to_string(b) : "branch '" + name + "'";
}

Status check_options(const CageRigOptions& options) {
    if (options.depth < 1 || options.depth > 16)
        return error("depth ", options.depth, " is out of range [1, 16]");
    if (options.segments < 1 || options.segments > 64)
        return error("segments ", options.segments, " is out of range [1, 64]");
    if (!std::isfinite(options.margin) || options.margin <= 0.0f || options.margin > 1.0f)
        return error("margin ", options.margin, " is out of range (0, 1]");
    return ok_status();
}

// The stretch of branch b's parent skeleton that its seam collar can reach: the attachment
// point ± (max_seam_width + 1) parent radii + two base radii of b, as a polyline.
std::vector<SkeletonPoint> junction(const TreeModel& model, std::uint32_t b) {
    const Branch& branch = model.branches[b];
    if (branch.parent < 0) return {};
    const std::vector<SkeletonPoint>& parent = model.branches[branch.parent].skeleton;
    const float length = skeleton_length(parent);
    const SkeletonPoint at = skeleton_point_at(parent, branch.attach_parameter);
    const float reach = (max_seam_width + 1.0f) * at.radius + 2.0f * branch.skeleton.front().radius;
    const float from = branch.attach_parameter * length - reach;
    const float to = branch.attach_parameter * length + reach;
    // Point i is kept when a segment it ends overlaps [from, to].
    std::vector<float> arc(parent.size(), 0.0f);
    for (std::size_t i = 1; i < parent.size(); ++i)
        arc[i] = arc[i - 1] + glm::distance(parent[i - 1].position, parent[i].position);
    std::vector<SkeletonPoint> points;
    for (std::size_t i = 0; i < parent.size(); ++i) {
        const float before = arc[i > 0 ? i - 1 : 0];
        const float after = arc[i + 1 < parent.size() ? i + 1 : i];
        if (after >= from && before <= to) points.push_back(parent[i]);
    }
    return points;
}

// Builds the rig rooted at `root`. Cages go to `root` and to every descendant at most
// depth − 1 orders below it; the root's box holds the root's own vertices only when
// `root_box_is_branch_only` (the paper's global cage is the trunk's box), else its subtree's.
Result<CageRig> build_rig(const TreeModel& model, std::uint32_t root, bool root_box_is_branch_only,
                          const CageRigOptions& options) {
    if (Status s = validate(model, "cage rig"); !s) return s.error();
    if (Status s = check_options(options); !s) return s.error();

    const std::size_t branch_count = model.branches.size();
    std::vector<std::vector<std::uint32_t>> children(branch_count);
    for (std::uint32_t b = 0; b < branch_count; ++b)
        if (model.branches[b].parent >= 0) children[model.branches[b].parent].push_back(b);
    const BranchVertices own_vertices = branch_vertices(model);

    // Depth-first from the root: parents come before children and each subtree is contiguous.
    std::vector<std::uint32_t> order;
    std::vector<int> relative_order(branch_count, -1);
    std::vector<std::uint32_t> stack = {root};
    relative_order[root] = 0;
    while (!stack.empty()) {
        const std::uint32_t b = stack.back();
        stack.pop_back();
        order.push_back(b);
        for (auto it = children[b].rbegin(); it != children[b].rend(); ++it) {
            relative_order[*it] = relative_order[b] + 1;
            stack.push_back(*it);
        }
    }
    // Where each branch's subtree ends in `order` (a subtree is a contiguous stretch).
    std::vector<std::size_t> position(branch_count), subtree_end(branch_count);
    for (std::size_t i = 0; i < order.size(); ++i)
        position[order[i]] = i;
    for (std::size_t i = order.size(); i-- > 0;) {
        const std::uint32_t b = order[i];
        subtree_end[b] = i + 1;
        for (std::uint32_t c : children[b])
            subtree_end[b] = std::max(subtree_end[b], subtree_end[c]);
    }

    CageRig rig;
    rig.branch_cage.assign(branch_count, CageRig::no_cage);
    const std::size_t cage_vertex_count = box_cage_vertex_count(options.segments);
    const std::size_t cage_triangle_count = box_cage_triangle_count(options.segments);
    std::vector<std::uint32_t> subset;
    for (std::uint32_t b : order) {
        const std::int32_t parent_branch = model.branches[b].parent;
        const std::int32_t inherited =
            b == root ? CageRig::no_cage : rig.branch_cage[static_cast<std::size_t>(parent_branch)];
        rig.branch_cage[b] = inherited;
        if (relative_order[b] >= options.depth) continue;

        subset.clear();
        const bool own_only = b == root && root_box_is_branch_only;
        const std::size_t end = own_only ? position[b] + 1 : subtree_end[b];
        for (std::size_t i = position[b]; i < end; ++i) {
            const std::span<const std::uint32_t> vertices = own_vertices.of(order[i]);
            subset.insert(subset.end(), vertices.begin(), vertices.end());
        }
        if (subset.empty()) {
            if (b == root)
                return error(branch_label(model, b), " has no vertices to put a cage around");
            continue;  // nothing to bind: its sub-branches go with the parent's cage
        }
        const std::vector<SkeletonPoint>& skeleton = model.branches[b].skeleton;
        const std::size_t cage_index = rig.cages.size();
        Result<OrientedBox> box = fit_oriented_box(
            model.mesh.positions, subset, skeleton.front().position,
            skeleton.back().position - skeleton.front().position, options.margin,
            "cage rig: cage " + std::to_string(cage_index) + " around " + branch_label(model, b));
        if (!box) return box.error();

        Cage cage;
        cage.level = relative_order[b];
        cage.branch = b;
        cage.parent = inherited;
        cage.box = *box;
        cage.segments = options.segments;
        cage.first_vertex = static_cast<std::uint32_t>(rig.vertex_count());
        cage.vertex_count = static_cast<std::uint32_t>(cage_vertex_count);
        cage.triangles.resize(3 * cage_triangle_count);
        rig.rest_vertices.resize(rig.rest_vertices.size() + 3 * cage_vertex_count);
        box_cage_mesh(cage.box, options.segments,
                      std::span<float>(rig.rest_vertices).last(3 * cage_vertex_count),
                      cage.triangles);
        cage.junction = junction(model, b);
        rig.cages.push_back(std::move(cage));
        rig.branch_cage[b] = static_cast<std::int32_t>(cage_index);
    }
    assert(!rig.cages.empty());
    return rig;
}

}  // namespace

Result<CageRig> build_cage_rig(const TreeModel& model, const CageRigOptions& options) {
    if (model.branches.empty()) return error("the tree has no branches");
    return build_rig(model, 0, true, options);
}

Result<CageRig> build_branch_cage_rig(const TreeModel& model, std::uint32_t branch,
                                      const CageRigOptions& options) {
    if (branch >= model.branches.size())
        return error("branch ", branch, " does not exist (the tree has ", model.branches.size(),
                     " branches)");
    return build_rig(model, branch, false, options);
}

}  // namespace treecage
