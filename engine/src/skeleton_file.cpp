#include "treecage/engine/skeleton_file.hpp"

#include <algorithm>
#include <cassert>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <unordered_map>

#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "treecage/engine/atomic_file.hpp"

namespace treecage {
namespace {

using nlohmann::json;

template <class... Parts>
std::string text(const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    return out.str();
}

const char* assignment_name(VertexAssignment a) {
    switch (a) {
        case VertexAssignment::automatic:
            return "auto";
        case VertexAssignment::groups:
            return "groups";
        case VertexAssignment::components:
            return "components";
        case VertexAssignment::vertices:
            return "vertices";
    }
    return "auto";
}

std::string number(double value) {
    return json(value).dump();
}

}  // namespace

Result<SkeletonFile> parse_skeleton_file(std::string_view json_text, const std::string& where) {
    json root;
    try {
        root = json::parse(json_text.begin(), json_text.end());
    } catch (const json::parse_error& e) {
        // e.what() repeats the position with nlohmann's own prefix; keep the part after it.
        std::string what = e.what();
        if (const std::size_t colon = what.find(": "); colon != std::string::npos)
            what = what.substr(colon + 2);
        return Error{text(where, ": not valid JSON (at byte ", e.byte, "): ", what)};
    } catch (const json::out_of_range& e) {  // a number too large for a double: 1e99999
        return Error{text(where, ": not valid JSON: ", e.what())};
    }
    if (!root.is_object())
        return Error{where + ": a skeleton file is a JSON object with a \"branches\" array"};
    if (root.contains("format") &&
        (!root["format"].is_string() || root["format"] != "treecage-skeleton"))
        return Error{where + ": \"format\" must be \"treecage-skeleton\""};
    if (root.contains("version") && (!root["version"].is_number_integer() || root["version"] != 1))
        return Error{text(where, ": version ", root["version"].dump(),
                          " is not supported (this reader knows version 1)")};
    SkeletonFile file;
    if (root.contains("assign")) {
        const json& assign = root["assign"];
        bool known = false;
        for (VertexAssignment a : {VertexAssignment::automatic, VertexAssignment::groups,
                                   VertexAssignment::components, VertexAssignment::vertices})
            if (assign.is_string() && assign == assignment_name(a)) {
                file.assignment = a;
                known = true;
            }
        if (!known)
            return Error{text(where, ": \"assign\" is ", assign.dump(),
                              "; it must be \"auto\", \"groups\", \"components\" or \"vertices\"")};
    }
    if (!root.contains("branches") || !root["branches"].is_array() || root["branches"].empty())
        return Error{where + ": \"branches\" must be a non-empty array"};

    const json& branches = root["branches"];
    std::unordered_map<std::string, std::size_t> index_of;
    for (std::size_t i = 0; i < branches.size(); ++i) {
        const json& entry = branches[i];
        const std::string label = text("branches[", i, "]");
        if (!entry.is_object()) return Error{text(where, ": ", label, " is not an object")};
        if (!entry.contains("name") || !entry["name"].is_string() ||
            entry["name"].get<std::string>().empty())
            return Error{text(where, ": ", label, " needs a non-empty string \"name\"")};
        SkeletonFileBranch branch;
        branch.name = entry["name"].get<std::string>();
        const std::string who = text("branch '", branch.name, "' (", label, ")");
        if (!index_of.emplace(branch.name, i).second)
            return Error{text(where, ": ", who, ": the name is used by an earlier branch too")};
        if (entry.contains("parent") && !entry["parent"].is_null()) {
            if (!entry["parent"].is_string())
                return Error{text(where, ": ", who, ": \"parent\" must be a branch name or null")};
            branch.parent = entry["parent"].get<std::string>();
            if (branch.parent.empty())
                return Error{text(where, ": ", who, ": \"parent\" is an empty name")};
        }
        if (!entry.contains("points") || !entry["points"].is_array() || entry["points"].size() < 2)
            return Error{text(where, ": ", who,
                              ": \"points\" must be an array of at least 2 [x, y, z, radius]")};
        for (std::size_t k = 0; k < entry["points"].size(); ++k) {
            const json& point = entry["points"][k];
            if (!point.is_array() || point.size() != 4 ||
                !std::all_of(point.begin(), point.end(),
                             [](const json& v) { return v.is_number(); }))
                return Error{text(where, ": ", who, ": point ", k,
                                  " must be [x, y, z, radius], four numbers")};
            const SkeletonPoint p{
                {point[0].get<float>(), point[1].get<float>(), point[2].get<float>()},
                point[3].get<float>()};
            if (!std::isfinite(p.position.x) || !std::isfinite(p.position.y) ||
                !std::isfinite(p.position.z) || !std::isfinite(p.radius))
                return Error{text(where, ": ", who, ": point ", k, " is not finite")};
            if (p.radius < 0.0f)
                return Error{text(where, ": ", who, ": point ", k, " has a negative radius")};
            branch.skeleton.push_back(p);
        }
        if (entry.contains("attach_parameter")) {
            const json& t = entry["attach_parameter"];
            if (!t.is_number() || !(t.get<double>() >= 0.0 && t.get<double>() <= 1.0))
                return Error{
                    text(where, ": ", who, ": \"attach_parameter\" must be a number in [0, 1]")};
            branch.attach_parameter = t.get<float>();
        }
        if (entry.contains("groups")) {
            const json& groups = entry["groups"];
            if (!groups.is_array() || !std::all_of(groups.begin(), groups.end(),
                                                   [](const json& g) { return g.is_string(); }))
                return Error{text(where, ": ", who, ": \"groups\" must be an array of names")};
            for (const json& g : groups)
                branch.groups.push_back(g.get<std::string>());
        }
        file.branches.push_back(std::move(branch));
    }

    std::vector<std::string> roots;
    for (const SkeletonFileBranch& branch : file.branches) {
        if (branch.parent.empty()) {
            roots.push_back(branch.name);
            continue;
        }
        if (!index_of.contains(branch.parent))
            return Error{text(where, ": branch '", branch.name, "' names parent '", branch.parent,
                              "', which is not a branch in the file")};
        if (branch.parent == branch.name)
            return Error{text(where, ": branch '", branch.name, "' is its own parent")};
    }
    if (roots.empty())
        return Error{where +
                     ": no branch is the trunk (every branch has a parent, so the "
                     "parents form a cycle)"};
    if (roots.size() > 1)
        return Error{text(where, ": ", roots.size(), " branches have no parent ('", roots[0],
                          "', '", roots[1], "'", roots.size() > 2 ? ", ..." : "",
                          "); exactly one, the trunk, may have none")};
    for (const SkeletonFileBranch& start : file.branches) {
        std::vector<std::string> walk = {start.name};
        for (std::size_t at = index_of[start.name]; !file.branches[at].parent.empty();) {
            at = index_of[file.branches[at].parent];
            if (file.branches[at].name == start.name) {
                std::string chain;
                for (const std::string& name : walk)
                    chain += "'" + name + "' → ";
                return Error{
                    text(where, ": the parents form a cycle: ", chain, "'", start.name, "'")};
            }
            walk.push_back(file.branches[at].name);
            if (walk.size() > file.branches.size()) break;  // a cycle not through start
        }
    }
    return file;
}

Result<SkeletonFile> read_skeleton_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return Error{path + ": cannot open: " + std::strerror(errno)};
    std::ostringstream contents;
    contents << in.rdbuf();
    if (in.bad()) return Error{path + ": read failed"};
    return parse_skeleton_file(contents.str(), path);
}

std::string skeleton_file_json(const TreeModel& model) {
    std::ostringstream out;
    out << "{\n  \"format\": \"treecage-skeleton\",\n  \"version\": 1,\n"
        << "  \"assign\": \"groups\",\n  \"branches\": [";
    for (std::size_t b = 0; b < model.branches.size(); ++b) {
        const Branch& branch = model.branches[b];
        const std::string name = branch.name.empty() ? "branch_" + std::to_string(b) : branch.name;
        out << (b ? ",\n" : "\n") << "    {\"name\": " << json(name).dump() << ", \"parent\": ";
        if (branch.parent == Branch::no_parent) {
            out << "null";
        } else {
            const Branch& parent = model.branches[branch.parent];
            out << json(parent.name.empty() ? "branch_" + std::to_string(branch.parent)
                                            : parent.name)
                       .dump()
                << ", \"attach_parameter\": " << number(branch.attach_parameter);
        }
        out << ",\n     \"points\": [";
        for (std::size_t k = 0; k < branch.skeleton.size(); ++k) {
            const SkeletonPoint& p = branch.skeleton[k];
            out << (k ? ", " : "") << "[" << number(p.position.x) << ", " << number(p.position.y)
                << ", " << number(p.position.z) << ", " << number(p.radius) << "]";
        }
        out << "]}";
    }
    out << "\n  ]\n}\n";
    return out.str();
}

Status save_skeleton_file(const TreeModel& model, const std::string& path) {
    const std::string contents = skeleton_file_json(model);
    return write_file_atomically(path, [&](std::ostream& out) {
        out << contents;
        return ok_status();
    });
}

std::string default_skeleton_path(const std::string& mesh_path) {
    std::filesystem::path path(mesh_path);
    path.replace_extension(".skeleton.json");
    return path.string();
}

Result<TreeModel> apply_skeleton_file(const SkeletonFile& skeleton, const ImportedMesh& mesh,
                                      const std::string& where, std::vector<std::string>& notes) {
    if (Status valid = check_imported_mesh(mesh, where); !valid) return valid.error();
    assert(!skeleton.branches.empty());

    // Parents first: breadth-first from the trunk, children in file order.
    std::unordered_map<std::string, std::size_t> file_index;
    for (std::size_t i = 0; i < skeleton.branches.size(); ++i)
        file_index.emplace(skeleton.branches[i].name, i);
    std::vector<std::vector<std::size_t>> children(skeleton.branches.size());
    std::vector<std::size_t> visit;
    for (std::size_t i = 0; i < skeleton.branches.size(); ++i) {
        const std::string& parent = skeleton.branches[i].parent;
        if (parent.empty())
            visit.push_back(i);
        else
            children[file_index.at(parent)].push_back(i);
    }
    assert(visit.size() == 1);  // parse_skeleton_file() checked: one root, no cycles
    std::vector<std::uint32_t> model_index(skeleton.branches.size(), 0);
    TreeModel model;
    for (std::size_t k = 0; k < visit.size(); ++k) {
        const std::size_t i = visit[k];
        const SkeletonFileBranch& source = skeleton.branches[i];
        model_index[i] = static_cast<std::uint32_t>(k);
        Branch branch;
        branch.name = source.name;
        branch.skeleton = source.skeleton;
        if (!source.parent.empty()) {
            branch.parent = static_cast<std::int32_t>(model_index[file_index.at(source.parent)]);
            const Branch& parent = model.branches[branch.parent];
            branch.order = parent.order + 1;
            branch.attach_parameter = source.attach_parameter.value_or(
                distance_to_skeleton(parent.skeleton, source.skeleton.front().position).parameter);
        }
        model.branches.push_back(std::move(branch));
        for (std::size_t child : children[i])
            visit.push_back(child);
    }
    assert(visit.size() == skeleton.branches.size());

    // Which branch each mesh group names (its own name or one of its "groups").
    std::unordered_map<std::string, std::uint32_t> branch_of_name;
    for (std::size_t i = 0; i < skeleton.branches.size(); ++i) {
        branch_of_name.emplace(skeleton.branches[i].name, model_index[i]);
        for (const std::string& g : skeleton.branches[i].groups)
            branch_of_name.emplace(g, model_index[i]);
    }
    std::vector<std::int64_t> branch_of_group(mesh.group_names.size(), -1);
    for (std::size_t g = 0; g < mesh.group_names.size(); ++g)
        if (auto found = branch_of_name.find(mesh.group_names[g]); found != branch_of_name.end())
            branch_of_group[g] = found->second;
    bool every_group_matches = !mesh.groups.empty();
    for (std::uint32_t g : mesh.groups)
        if (branch_of_group[g] < 0) every_group_matches = false;

    VertexAssignment assignment = skeleton.assignment;
    if (assignment == VertexAssignment::automatic)
        assignment = every_group_matches ? VertexAssignment::groups : VertexAssignment::vertices;
    if (assignment == VertexAssignment::groups && mesh.groups.empty())
        return Error{where +
                     ": the skeleton file assigns vertices by group, but the mesh has no "
                     "groups (OBJ g/o, glTF node names); use \"assign\": \"vertices\""};

    const std::size_t vertex_count = mesh.vertex_count();
    const std::vector<std::uint32_t> nearest =
        nearest_branch_surface(model.branches, mesh.positions);
    std::vector<std::uint32_t> branch_ids(vertex_count, 0);
    if (assignment == VertexAssignment::groups) {
        std::size_t unmatched = 0;
        std::map<std::string, std::size_t> unmatched_groups;
        for (std::size_t v = 0; v < vertex_count; ++v) {
            const std::int64_t b = branch_of_group[mesh.groups[v]];
            if (b >= 0) {
                branch_ids[v] = static_cast<std::uint32_t>(b);
            } else {
                branch_ids[v] = nearest[v];
                ++unmatched;
                ++unmatched_groups[mesh.group_names[mesh.groups[v]]];
            }
        }
        notes.push_back("vertices assigned to branches by group name");
        if (unmatched > 0) {
            std::string names;
            for (const auto& [name, count] : unmatched_groups)
                names += (names.empty() ? "'" : ", '") + name + "'";
            notes.push_back(text(unmatched, " vertices are in groups that name no branch (", names,
                                 "); they went to the branch whose bark is nearest"));
        }
    } else {
        // Components vote; in "vertices" mode only leaf pieces stay whole (a leaf is not torn
        // between two twigs), bark vertices each take their nearest branch.
        glm::vec3 lower = mesh.positions.front(), upper = lower;
        for (const glm::vec3& p : mesh.positions) {
            lower = glm::min(lower, p);
            upper = glm::max(upper, p);
        }
        const MeshComponents components =
            connected_components(mesh.positions, mesh.indices, 1e-6f * glm::length(upper - lower));
        std::vector<std::map<std::uint32_t, std::size_t>> votes(components.count);
        std::vector<std::size_t> leaf_count(components.count, 0), size(components.count, 0);
        for (std::size_t v = 0; v < vertex_count; ++v) {
            const std::uint32_t c = components.component_of_vertex[v];
            ++votes[c][nearest[v]];
            ++size[c];
            if (mesh.materials[v] == Material::leaf) ++leaf_count[c];
        }
        std::vector<std::uint32_t> winner(components.count, 0);
        for (std::uint32_t c = 0; c < components.count; ++c)
            winner[c] =
                std::max_element(votes[c].begin(), votes[c].end(),
                                 [](const auto& a, const auto& b) { return a.second < b.second; })
                    ->first;
        for (std::size_t v = 0; v < vertex_count; ++v) {
            const std::uint32_t c = components.component_of_vertex[v];
            const bool whole =
                assignment == VertexAssignment::components || 2 * leaf_count[c] > size[c];
            branch_ids[v] = whole ? winner[c] : nearest[v];
        }
        notes.push_back(assignment == VertexAssignment::components
                            ? "each connected piece went whole to the branch nearest most of it"
                            : "each bark vertex went to the branch whose bark is nearest, each "
                              "leaf whole to the branch nearest most of it");
    }

    model.mesh.positions = mesh.positions;
    model.mesh.normals = mesh.normals;
    model.mesh.uvs = mesh.uvs;
    model.mesh.indices = mesh.indices;
    model.mesh.materials = mesh.materials;
    model.mesh.branch_ids = std::move(branch_ids);
    return model;
}

}  // namespace treecage
