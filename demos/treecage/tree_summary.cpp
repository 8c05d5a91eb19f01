#include "tree_summary.hpp"

#include <algorithm>
#include <cstdio>
#include <map>

namespace treecage::cli {

void print_tree_summary(std::ostream& out, const TreeModel& model) {
    std::map<int, std::size_t> branches_per_order;
    for (const Branch& branch : model.branches)
        ++branches_per_order[branch.order];
    const std::size_t leaf_vertices = static_cast<std::size_t>(
        std::count(model.mesh.materials.begin(), model.mesh.materials.end(), Material::leaf));
    const Bounds bounds = mesh_bounds(model.mesh);
    char line[256];
    out << "branches:  " << model.branches.size() << " (";
    bool first = true;
    for (const auto& [order, count] : branches_per_order) {
        out << (first ? "" : ", ") << "order " << order << ": " << count;
        first = false;
    }
    out << ")\n";
    out << "vertices:  " << model.mesh.vertex_count() << " (bark "
        << model.mesh.vertex_count() - leaf_vertices << ", leaf " << leaf_vertices << ")\n";
    out << "triangles: " << model.mesh.triangle_count() << "\n";
    std::snprintf(line, sizeof line, "bounds:    [%.3f, %.3f, %.3f] .. [%.3f, %.3f, %.3f] m\n",
                  bounds.min.x, bounds.min.y, bounds.min.z, bounds.max.x, bounds.max.y,
                  bounds.max.z);
    out << line;
    std::snprintf(line, sizeof line, "height:    %.3f m\n", bounds.extent().y);
    out << line;
}

}  // namespace treecage::cli
