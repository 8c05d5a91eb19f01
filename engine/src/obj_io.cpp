#include "treecage/engine/obj_io.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <unordered_map>

#include "treecage/engine/atomic_file.hpp"
#include "treecage/engine/skeleton_file.hpp"

namespace treecage {
namespace {

template <class... Parts>
std::string text(const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    return out.str();
}

void append_float(std::string& out, float value) {
    char buffer[32];
    const auto written = std::to_chars(buffer, buffer + sizeof buffer, value);
    out.append(buffer, written.ptr);
}

void append_index(std::string& out, std::uint64_t value) {
    char buffer[24];
    const auto written = std::to_chars(buffer, buffer + sizeof buffer, value);
    out.append(buffer, written.ptr);
}

// A branch name as one OBJ group name: the rest of the `g` line, so no line breaks.
std::string group_name(const TreeModel& model, std::uint32_t branch) {
    std::string name = model.branches[branch].name;
    if (name.empty()) name = "branch_" + std::to_string(branch);
    for (char& c : name)
        if (c == '\n' || c == '\r' || c == '\t') c = '_';
    return name;
}

const char* material_name(Material m) {
    return m == Material::leaf ? "leaf" : "bark";
}

// Fills the temporary file of `file` (not yet committed); errors name the target.
Status write_temporary(const AtomicFile& file, const std::string& contents) {
    std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
    if (!out) return Error{file.target() + ": cannot write: " + std::strerror(errno)};
    out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    out.flush();
    if (!out) return Error{file.target() + ": write failed (disk full?)"};
    return ok_status();
}

std::string obj_text(const TreeModel& model, const ObjSaveOptions& options,
                     const std::string& mtl_name) {
    const Mesh& mesh = model.mesh;
    std::string out;
    out.reserve(mesh.vertex_count() * 96 + mesh.indices.size() * 12);
    out += "# treecage: " + std::to_string(mesh.vertex_count()) + " vertices, " +
           std::to_string(mesh.triangle_count()) + " triangles, " +
           std::to_string(model.branches.size()) + " branches\n";
    out += "mtllib " + mtl_name + "\n";
    for (const glm::vec3& p : mesh.positions) {
        out += "v ";
        append_float(out, p.x);
        out += ' ';
        append_float(out, p.y);
        out += ' ';
        append_float(out, p.z);
        out += '\n';
    }
    for (const glm::vec2& uv : mesh.uvs) {
        out += "vt ";
        append_float(out, uv.x);
        out += ' ';
        append_float(out, 1.0f - uv.y);  // OBJ's v runs bottom-up, glTF's top-down
        out += '\n';
    }
    for (const glm::vec3& n : mesh.normals) {
        out += "vn ";
        append_float(out, n.x);
        out += ' ';
        append_float(out, n.y);
        out += ' ';
        append_float(out, n.z);
        out += '\n';
    }
    std::optional<std::uint32_t> current_branch;
    std::optional<Material> current_material;
    for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
        const std::uint32_t first = mesh.indices[t];
        if (options.branch_groups && current_branch != mesh.branch_ids[first]) {
            current_branch = mesh.branch_ids[first];
            out += "g " + group_name(model, *current_branch) + "\n";
            current_material.reset();  // some readers scope materials to groups
        }
        if (current_material != mesh.materials[first]) {
            current_material = mesh.materials[first];
            out += std::string("usemtl ") + material_name(*current_material) + "\n";
        }
        out += 'f';
        for (int k = 0; k < 3; ++k) {
            const std::uint64_t index = mesh.indices[t + k] + 1ull;
            out += ' ';
            append_index(out, index);
            out += '/';
            append_index(out, index);
            out += '/';
            append_index(out, index);
        }
        out += '\n';
    }
    return out;
}

const char* mtl_text() {
    // Colours match the glTF export's pbrMetallicRoughness base colours.
    return "# treecage materials\n"
           "newmtl bark\n"
           "Ka 0 0 0\nKd 0.36 0.25 0.17\nKs 0.02 0.02 0.02\nNs 8\nd 1\nillum 2\n"
           "\n"
           "newmtl leaf\n"
           "Ka 0 0 0\nKd 0.22 0.5 0.16\nKs 0.05 0.05 0.05\nNs 16\nd 1\nillum 2\n";
}

// ---------------------------------------------------------------------------------------------
// Parsing.

bool is_space(char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

std::string_view trim(std::string_view s) {
    while (!s.empty() && is_space(s.front()))
        s.remove_prefix(1);
    while (!s.empty() && is_space(s.back()))
        s.remove_suffix(1);
    return s;
}

std::string_view next_token(std::string_view& rest) {
    rest = trim(rest);
    std::size_t end = 0;
    while (end < rest.size() && !is_space(rest[end]))
        ++end;
    const std::string_view token = rest.substr(0, end);
    rest.remove_prefix(end);
    return token;
}

bool parse_float(std::string_view token, float& value) {
    if (!token.empty() && token.front() == '+') token.remove_prefix(1);
    const auto [end, error] = std::from_chars(token.data(), token.data() + token.size(), value);
    // from_chars reports out-of-range (e.g. 1e99) as an error; such a coordinate is unusable.
    return error == std::errc() && end == token.data() + token.size();
}

bool parse_index(std::string_view token, std::int64_t& value) {
    if (!token.empty() && token.front() == '+') token.remove_prefix(1);
    const auto [end, error] = std::from_chars(token.data(), token.data() + token.size(), value);
    return error == std::errc() && end == token.data() + token.size() && value != 0;
}

bool is_leaf_material(std::string_view name) {
    std::string lower(name);
    std::transform(lower.begin(), lower.end(), lower.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    for (const char* word : {"leaf", "leaves", "foliage", "needle", "frond"})
        if (lower.find(word) != std::string::npos) return true;
    return false;
}

// One face corner before index resolution: 0-based indices, −1 = absent.
struct Corner {
    std::int64_t position = -1, uv = -1, normal = -1;
};

struct CornerKey {
    std::int64_t position, uv, normal;
    bool leaf;
    bool operator==(const CornerKey&) const = default;
};

struct CornerKeyHash {
    std::size_t operator()(const CornerKey& k) const {
        std::uint64_t h = static_cast<std::uint64_t>(k.position) * 0x9E3779B97F4A7C15ull;
        h ^= static_cast<std::uint64_t>(k.uv) * 0xC2B2AE3D27D4EB4Full + (h << 6) + (h >> 2);
        h ^= static_cast<std::uint64_t>(k.normal) * 0x165667B19E3779F9ull + (h << 6) + (h >> 2);
        return static_cast<std::size_t>(h ^ (k.leaf ? 0x51ull : 0ull));
    }
};

}  // namespace

Result<ImportedMesh> parse_obj(std::string_view source, const std::string& where) {
    if (const std::size_t nul = source.find('\0'); nul != std::string_view::npos)
        return Error{text(where, ": not an OBJ file (binary data at byte ", nul, ")")};

    std::vector<glm::vec3> positions;
    std::vector<glm::vec2> uvs;
    std::vector<glm::vec3> normals;
    struct Face {
        std::size_t first_corner, corner_count, line;
        bool leaf;
        std::uint32_t group;
    };
    std::vector<Corner> corners;
    std::vector<Face> faces;
    std::vector<std::string> group_names;
    std::unordered_map<std::string, std::uint32_t> group_index;
    std::optional<std::uint32_t> group;
    bool leaf = false;
    bool explicit_groups = false;  // a `g` or `o` line: else one implicit group, no grouping
    auto use_group = [&](std::string_view name_view) {
        std::string name(trim(name_view));
        if (name.empty()) name = "default";
        auto [it, inserted] =
            group_index.emplace(name, static_cast<std::uint32_t>(group_names.size()));
        if (inserted) group_names.push_back(name);
        group = it->second;
    };

    std::size_t line_number = 0;
    std::string joined;  // a line continued with a trailing backslash
    std::size_t at = 0;
    while (at < source.size()) {
        std::size_t end = source.find('\n', at);
        if (end == std::string_view::npos) end = source.size();
        std::string_view line = source.substr(at, end - at);
        at = end + 1;
        ++line_number;
        const std::size_t first_line = line_number;
        if (!trim(line).empty() && trim(line).back() == '\\') {
            joined.clear();
            while (!trim(line).empty() && trim(line).back() == '\\') {
                const std::string_view part = trim(line);
                joined.append(part.substr(0, part.size() - 1));
                joined += ' ';
                if (at >= source.size()) {
                    line = {};
                    break;
                }
                end = source.find('\n', at);
                if (end == std::string_view::npos) end = source.size();
                line = source.substr(at, end - at);
                at = end + 1;
                ++line_number;
            }
            joined.append(line);
            line = joined;
        }
        if (const std::size_t hash = line.find('#'); hash != std::string_view::npos)
            line = line.substr(0, hash);
        std::string_view rest = line;
        const std::string_view keyword = next_token(rest);
        auto fail = [&](const auto&... parts) {
            return Error{text(where, ":", first_line, ": ", parts...)};
        };
        if (keyword.empty()) continue;
        if (keyword == "v" || keyword == "vn") {
            glm::vec3 value;
            for (int k = 0; k < 3; ++k) {
                const std::string_view token = next_token(rest);
                if (!parse_float(token, value[k]))
                    return fail("cannot read ", keyword == "v" ? "vertex" : "normal",
                                " coordinate '", token, "' (", keyword, " needs three numbers)");
            }
            if (!std::isfinite(value.x) || !std::isfinite(value.y) || !std::isfinite(value.z))
                return fail(keyword == "v" ? "vertex" : "normal", " coordinate is NaN or infinite");
            (keyword == "v" ? positions : normals).push_back(value);
        } else if (keyword == "vt") {
            glm::vec2 value(0.0f);
            const std::string_view u = next_token(rest);
            if (!parse_float(u, value.x)) return fail("cannot read texture coordinate '", u, "'");
            const std::string_view v = next_token(rest);
            if (!v.empty() && !parse_float(v, value.y))
                return fail("cannot read texture coordinate '", v, "'");
            if (!std::isfinite(value.x) || !std::isfinite(value.y))
                return fail("texture coordinate is NaN or infinite");
            uvs.push_back({value.x, 1.0f - value.y});
        } else if (keyword == "f") {
            if (!group) use_group("default");
            Face face{corners.size(), 0, first_line, leaf, *group};
            for (std::string_view token = next_token(rest); !token.empty();
                 token = next_token(rest)) {
                Corner corner;
                std::array<std::string_view, 3> parts{};
                std::size_t part = 0, start = 0;
                for (std::size_t i = 0; i <= token.size(); ++i)
                    if (i == token.size() || token[i] == '/') {
                        if (part >= 3) return fail("face corner '", token, "' has too many parts");
                        parts[part++] = token.substr(start, i - start);
                        start = i + 1;
                    }
                std::array<std::int64_t*, 3> targets = {&corner.position, &corner.uv,
                                                        &corner.normal};
                std::array<std::size_t, 3> counts = {positions.size(), uvs.size(), normals.size()};
                for (std::size_t k = 0; k < part; ++k) {
                    if (parts[k].empty()) {
                        if (k == 0) return fail("face corner '", token, "' has no vertex index");
                        continue;
                    }
                    std::int64_t index;
                    if (!parse_index(parts[k], index))
                        return fail("cannot read face index '", parts[k], "' in '", token, "'");
                    // Negative indices count back from the latest element; positive ones are
                    // checked once the whole file is read.
                    *targets[k] =
                        index < 0 ? static_cast<std::int64_t>(counts[k]) + index : index - 1;
                    if (*targets[k] < 0)
                        return fail("face index ", index, " in '", token, "' points before the ",
                                    k == 0   ? "first vertex"
                                    : k == 1 ? "first uv"
                                             : "first normal");
                }
                corners.push_back(corner);
                ++face.corner_count;
            }
            if (face.corner_count < 3)
                return fail("face has ", face.corner_count, " corners; it needs at least 3");
            faces.push_back(face);
        } else if (keyword == "g" || keyword == "o") {
            // An `o` starts an object named like its group until a `g` inside it says otherwise.
            use_group(rest);
            explicit_groups = true;
        } else if (keyword == "usemtl") {
            leaf = is_leaf_material(trim(rest));
        }
        // mtllib, s, l, p, curves and anything else: not needed for a triangle mesh.
    }

    // Resolve corners into vertices. Position i stays vertex i for its first (vt, vn,
    // material); other combinations become new vertices after the positions.
    ImportedMesh mesh;
    const std::size_t position_count = positions.size();
    mesh.positions = positions;
    mesh.uvs.assign(position_count, glm::vec2(0.0f));
    mesh.normals.assign(position_count, glm::vec3(0.0f));
    mesh.materials.assign(position_count, Material::bark);
    std::vector<std::uint32_t> groups(position_count, 0);
    std::vector<bool> has_normal(position_count, false);
    std::vector<std::optional<CornerKey>> first_use(position_count);
    std::unordered_map<CornerKey, std::uint32_t, CornerKeyHash> extra;
    std::vector<std::uint32_t> polygon;
    for (const Face& face : faces) {
        polygon.clear();
        for (std::size_t c = face.first_corner; c < face.first_corner + face.corner_count; ++c) {
            const Corner& corner = corners[c];
            auto out_of_range = [&](const char* what, std::int64_t index, std::size_t count) {
                return Error{text(where, ":", face.line, ": face uses ", what, " ", index + 1,
                                  ", but the file has only ", count)};
            };
            if (corner.position >= static_cast<std::int64_t>(position_count))
                return out_of_range("vertex", corner.position, position_count);
            if (corner.uv >= static_cast<std::int64_t>(uvs.size()))
                return out_of_range("texture coordinate", corner.uv, uvs.size());
            if (corner.normal >= static_cast<std::int64_t>(normals.size()))
                return out_of_range("normal", corner.normal, normals.size());
            const CornerKey key{corner.position, corner.uv, corner.normal, face.leaf};
            const auto position = static_cast<std::size_t>(corner.position);
            std::uint32_t vertex;
            if (!first_use[position] || *first_use[position] == key) {
                vertex = static_cast<std::uint32_t>(position);
                first_use[position] = key;
            } else if (auto found = extra.find(key); found != extra.end()) {
                vertex = found->second;
            } else {
                vertex = static_cast<std::uint32_t>(mesh.positions.size());
                extra.emplace(key, vertex);
                mesh.positions.push_back(positions[position]);
                mesh.uvs.emplace_back(0.0f);
                mesh.normals.emplace_back(0.0f);
                mesh.materials.push_back(Material::bark);
                groups.push_back(0);
                has_normal.push_back(false);
            }
            if (corner.uv >= 0) mesh.uvs[vertex] = uvs[static_cast<std::size_t>(corner.uv)];
            if (corner.normal >= 0) {
                mesh.normals[vertex] = normals[static_cast<std::size_t>(corner.normal)];
                has_normal[vertex] = true;
            }
            mesh.materials[vertex] = face.leaf ? Material::leaf : Material::bark;
            groups[vertex] = face.group;
            polygon.push_back(vertex);
        }
        for (std::size_t k = 1; k + 1 < polygon.size(); ++k)
            mesh.indices.insert(mesh.indices.end(), {polygon[0], polygon[k], polygon[k + 1]});
    }
    if (mesh.indices.empty())
        return Error{where + ": the mesh is empty (no faces" +
                     (position_count == 0 ? ", no vertices)" : ")")};

    if (std::find(has_normal.begin(), has_normal.end(), false) != has_normal.end()) {
        Mesh computed;
        computed.positions = mesh.positions;
        computed.indices = mesh.indices;
        compute_vertex_normals(computed);
        for (std::size_t v = 0; v < mesh.positions.size(); ++v)
            if (!has_normal[v]) mesh.normals[v] = computed.normals[v];
    }
    if (explicit_groups) {
        mesh.groups = std::move(groups);
        mesh.group_names = std::move(group_names);
    }
    if (Status valid = check_imported_mesh(mesh, where); !valid) return valid.error();
    return mesh;
}

Result<ImportedMesh> read_obj(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return Error{path + ": cannot open: " + std::strerror(errno)};
    std::ostringstream contents;
    contents << in.rdbuf();
    if (in.bad()) return Error{path + ": read failed"};
    return parse_obj(contents.str(), path);
}

Status save_tree_obj(const TreeModel& model, const std::string& path,
                     const ObjSaveOptions& options) {
    const std::filesystem::path obj_path(path);
    std::filesystem::path mtl_path = obj_path;
    mtl_path.replace_extension(".mtl");
    AtomicFile obj_file(path);
    AtomicFile mtl_file(mtl_path.string());
    if (Status s = write_temporary(mtl_file, mtl_text()); !s) return s;
    if (Status s =
            write_temporary(obj_file, obj_text(model, options, mtl_path.filename().string()));
        !s)
        return s;
    std::optional<AtomicFile> skeleton;
    if (options.branch_groups && options.skeleton_file) {
        skeleton.emplace(default_skeleton_path(path));
        if (Status s = write_temporary(*skeleton, skeleton_file_json(model)); !s) return s;
    }
    // Every file is complete before any appears; the .obj last, so that a reader never finds
    // an .obj whose companions are missing.
    if (Status s = mtl_file.commit(); !s) return s;
    if (skeleton)
        if (Status s = skeleton->commit(); !s) return s;
    return obj_file.commit();
}

}  // namespace treecage
