#include "treecage/engine/gltf_io.hpp"

#include <tiny_gltf.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>
#include <unordered_map>

#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <glm/mat4x4.hpp>
#include <glm/matrix.hpp>
#include <nlohmann/json.hpp>

#include "gltf_writer.hpp"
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

bool finite(const glm::vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

std::string lowercase(std::string s) {
    std::transform(s.begin(), s.end(), s.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return s;
}

std::string branch_name(const TreeModel& model, std::size_t b) {
    return model.branches[b].name.empty() ? "branch_" + std::to_string(b) : model.branches[b].name;
}

// A little-endian 32-bit field of a GLB header.
std::uint32_t read_u32(const unsigned char* p) {
    return static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
           static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24;
}

// Colours shared with the OBJ export's .mtl (linear pbrMetallicRoughness base colours).
constexpr std::array<double, 4> bark_colour = {0.36, 0.25, 0.17, 1.0};
constexpr std::array<double, 4> leaf_colour = {0.22, 0.5, 0.16, 1.0};

// =============================================================================================
// Writing.

// Appends `bytes` to the buffer as a new buffer view (4-byte aligned); returns its index.
int add_view(tinygltf::Model& gltf, const void* bytes, std::size_t size, int target) {
    std::vector<unsigned char>& data = gltf.buffers[0].data;
    while (data.size() % 4 != 0)
        data.push_back(0);
    tinygltf::BufferView view;
    view.buffer = 0;
    view.byteOffset = data.size();
    view.byteLength = size;
    view.target = target;
    const auto* begin = static_cast<const unsigned char*>(bytes);
    data.insert(data.end(), begin, begin + size);
    gltf.bufferViews.push_back(view);
    return static_cast<int>(gltf.bufferViews.size() - 1);
}

template <class T>
int add_accessor(tinygltf::Model& gltf, const std::vector<T>& values, int component_type, int type,
                 std::size_t count, int target) {
    tinygltf::Accessor accessor;
    accessor.bufferView = add_view(gltf, values.data(), values.size() * sizeof(T), target);
    accessor.componentType = component_type;
    accessor.type = type;
    accessor.count = count;
    gltf.accessors.push_back(accessor);
    return static_cast<int>(gltf.accessors.size() - 1);
}

tinygltf::Material make_material(const char* name, const std::array<double, 4>& colour,
                                 double roughness, bool double_sided) {
    tinygltf::Material material;
    material.name = name;
    material.pbrMetallicRoughness.baseColorFactor.assign(colour.begin(), colour.end());
    material.pbrMetallicRoughness.metallicFactor = 0.0;
    material.pbrMetallicRoughness.roughnessFactor = roughness;
    material.doubleSided = double_sided;
    material.emissiveFactor = {0.0, 0.0, 0.0};  // tinygltf 2.7 writes [] when left empty
    return material;
}

// Runs of equal values: [[value, count], ...]; the order of a sequence that was split by value.
template <class Sequence, class Value>
json runs_of(const Sequence& sequence, Value value_of) {
    json runs = json::array();
    for (std::size_t i = 0; i < sequence.size();) {
        const auto value = value_of(sequence[i]);
        std::size_t j = i;
        while (j < sequence.size() && value_of(sequence[j]) == value)
            ++j;
        runs.push_back(json::array({static_cast<int>(value), static_cast<std::int64_t>(j - i)}));
        i = j;
    }
    return runs;
}

// Writes `size` bytes to `file`'s temporary file; errors name the target.
Status write_bytes(std::ostream& out, const AtomicFile& file, const void* data, std::size_t size) {
    out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
    if (!out) return Error{file.target() + ": write failed (disk full?)"};
    return ok_status();
}

void put_u32(std::ostream& out, std::uint32_t v) {
    const char bytes[4] = {static_cast<char>(v & 0xffu), static_cast<char>((v >> 8) & 0xffu),
                           static_cast<char>((v >> 16) & 0xffu),
                           static_cast<char>((v >> 24) & 0xffu)};
    out.write(bytes, 4);
}

}  // namespace

namespace gltf_detail {

TreeDocument build_tree_document(const TreeModel& model, const GltfSaveOptions& options) {
    const Mesh& mesh = model.mesh;
    const std::size_t vertex_count = mesh.vertex_count();
    tinygltf::Model gltf;
    gltf.asset.version = "2.0";
    gltf.asset.generator = "treecage";
    gltf.buffers.resize(1);

    // Shared vertex attributes.
    std::vector<float> flat_positions, flat_normals, flat_uvs;
    flat_positions.reserve(3 * vertex_count);
    glm::vec3 lower = mesh.positions.front(), upper = lower;
    for (const glm::vec3& p : mesh.positions) {
        flat_positions.insert(flat_positions.end(), {p.x, p.y, p.z});
        lower = glm::min(lower, p);
        upper = glm::max(upper, p);
    }
    for (const glm::vec3& n : mesh.normals)
        flat_normals.insert(flat_normals.end(), {n.x, n.y, n.z});
    for (const glm::vec2& uv : mesh.uvs)
        flat_uvs.insert(flat_uvs.end(), {uv.x, uv.y});
    std::map<std::string, int> attributes;
    attributes["POSITION"] =
        add_accessor(gltf, flat_positions, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3,
                     vertex_count, TINYGLTF_TARGET_ARRAY_BUFFER);
    gltf.accessors.back().minValues = {lower.x, lower.y, lower.z};
    gltf.accessors.back().maxValues = {upper.x, upper.y, upper.z};
    attributes["NORMAL"] =
        add_accessor(gltf, flat_normals, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3,
                     vertex_count, TINYGLTF_TARGET_ARRAY_BUFFER);
    attributes["TEXCOORD_0"] =
        add_accessor(gltf, flat_uvs, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC2,
                     vertex_count, TINYGLTF_TARGET_ARRAY_BUFFER);
    if (options.hierarchy) {
        // Float holds every integer below 2^24 exactly, and validators accept float
        // attributes without the 4-byte element alignment that a 16-bit scalar would need.
        std::vector<float> ids(mesh.branch_ids.begin(), mesh.branch_ids.end());
        attributes["_BRANCH_ID"] =
            add_accessor(gltf, ids, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_SCALAR,
                         vertex_count, TINYGLTF_TARGET_ARRAY_BUFFER);
    }
    if (options.skin) {
        std::vector<std::uint16_t> joints(4 * vertex_count, 0);
        std::vector<float> weights(4 * vertex_count, 0.0f);
        for (std::size_t v = 0; v < vertex_count; ++v) {
            joints[4 * v] = static_cast<std::uint16_t>(mesh.branch_ids[v]);
            weights[4 * v] = 1.0f;
        }
        attributes["JOINTS_0"] =
            add_accessor(gltf, joints, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, TINYGLTF_TYPE_VEC4,
                         vertex_count, TINYGLTF_TARGET_ARRAY_BUFFER);
        attributes["WEIGHTS_0"] =
            add_accessor(gltf, weights, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC4,
                         vertex_count, TINYGLTF_TARGET_ARRAY_BUFFER);
    }

    // One primitive per material in use; a triangle's material is its first vertex's.
    tinygltf::Mesh gltf_mesh;
    gltf_mesh.name = "tree";
    std::array<int, 2> primitive_of_material = {-1, -1};
    json extras;
    for (Material material : {Material::bark, Material::leaf}) {
        std::vector<std::uint32_t> indices;
        for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3)
            if (mesh.materials[mesh.indices[t]] == material)
                indices.insert(indices.end(), mesh.indices.begin() + static_cast<std::ptrdiff_t>(t),
                               mesh.indices.begin() + static_cast<std::ptrdiff_t>(t + 3));
        if (indices.empty()) continue;
        gltf.materials.push_back(material == Material::leaf
                                     ? make_material("leaf", leaf_colour, 0.7, true)
                                     : make_material("bark", bark_colour, 0.9, false));
        tinygltf::Primitive primitive;
        primitive.attributes = attributes;
        primitive.indices =
            add_accessor(gltf, indices, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR,
                         indices.size(), TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
        primitive.material = static_cast<int>(gltf.materials.size() - 1);
        primitive.mode = TINYGLTF_MODE_TRIANGLES;  // tinygltf 2.7 would write −1
        primitive_of_material[static_cast<int>(material)] =
            static_cast<int>(gltf_mesh.primitives.size());
        gltf_mesh.primitives.push_back(std::move(primitive));
    }
    gltf.meshes.push_back(std::move(gltf_mesh));

    tinygltf::Node mesh_node;
    mesh_node.name = "tree";  // an unnamed all-default node would be written as null
    mesh_node.mesh = 0;
    gltf.nodes.push_back(mesh_node);
    tinygltf::Scene scene;
    scene.name = "tree";
    scene.nodes.push_back(0);

    if (options.hierarchy || options.skin) {
        // Branch nodes placed at their bases, relative to the parent's base.
        const int first_branch_node = static_cast<int>(gltf.nodes.size());
        for (std::size_t b = 0; b < model.branches.size(); ++b) {
            const Branch& branch = model.branches[b];
            tinygltf::Node node;
            node.name = branch_name(model, b);
            glm::vec3 offset = branch.skeleton.front().position;
            if (branch.parent != Branch::no_parent)
                offset -= model.branches[branch.parent].skeleton.front().position;
            node.translation = {offset.x, offset.y, offset.z};
            gltf.nodes.push_back(node);
        }
        for (std::size_t b = 1; b < model.branches.size(); ++b)
            gltf.nodes[first_branch_node + model.branches[b].parent].children.push_back(
                first_branch_node + static_cast<int>(b));
        scene.nodes.push_back(first_branch_node);

        if (options.skin) {
            tinygltf::Skin skin;
            skin.name = "branches";
            skin.skeleton = first_branch_node;
            std::vector<float> inverse_bind(16 * model.branches.size(), 0.0f);
            for (std::size_t b = 0; b < model.branches.size(); ++b) {
                skin.joints.push_back(first_branch_node + static_cast<int>(b));
                // Joints only translate: the inverse bind matrix moves the base to the origin.
                const glm::vec3 base = model.branches[b].skeleton.front().position;
                float* m = &inverse_bind[16 * b];
                m[0] = m[5] = m[10] = m[15] = 1.0f;
                m[12] = -base.x;
                m[13] = -base.y;
                m[14] = -base.z;
            }
            skin.inverseBindMatrices =
                add_accessor(gltf, inverse_bind, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_MAT4,
                             model.branches.size(), 0);
            gltf.skins.push_back(skin);
            gltf.nodes[0].skin = 0;
        }
    }
    gltf.scenes.push_back(scene);
    gltf.defaultScene = 0;

    if (options.hierarchy) {
        json branches = json::array();
        for (std::size_t b = 0; b < model.branches.size(); ++b) {
            const Branch& branch = model.branches[b];
            json skeleton = json::array();
            for (const SkeletonPoint& p : branch.skeleton)
                skeleton.push_back(json::array(
                    {static_cast<double>(p.position.x), static_cast<double>(p.position.y),
                     static_cast<double>(p.position.z), static_cast<double>(p.radius)}));
            branches.push_back({{"name", branch_name(model, b)},
                                {"parent", branch.parent},
                                {"order", branch.order},
                                {"attach_parameter", static_cast<double>(branch.attach_parameter)},
                                {"skeleton", std::move(skeleton)}});
        }
        // Splitting triangles by material loses their order; these runs put it back, and keep
        // the material of vertices no triangle (or a triangle of the other material) uses.
        std::vector<Material> triangle_materials;
        for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3)
            triangle_materials.push_back(mesh.materials[mesh.indices[t]]);
        json treecage = {
            {"version", 1},
            {"mesh", 0},
            {"branches", std::move(branches)},
            {"triangle_runs",
             runs_of(triangle_materials,
                     [&](Material m) { return primitive_of_material[static_cast<int>(m)]; })},
            {"vertex_material_runs",
             runs_of(mesh.materials, [](Material m) { return static_cast<int>(m); })}};
        extras = json{{"treecage", std::move(treecage)}};
    }
    while (gltf.buffers[0].data.size() % 4 != 0)
        gltf.buffers[0].data.push_back(0);
    return {std::move(gltf), std::move(extras)};
}

int add_zero_view(tinygltf::Model& gltf, std::size_t size, int target) {
    std::vector<unsigned char>& data = gltf.buffers[0].data;
    tinygltf::BufferView view;
    view.buffer = 0;
    view.byteOffset = static_cast<std::size_t>(padded_size(data.size()));
    view.byteLength = size;
    view.target = target;
    data.resize(view.byteOffset + size, 0);
    gltf.bufferViews.push_back(view);
    return static_cast<int>(gltf.bufferViews.size() - 1);
}

int add_view_accessor(tinygltf::Model& gltf, int view, int component_type, int type,
                      std::size_t count) {
    tinygltf::Accessor accessor;
    accessor.bufferView = view;
    accessor.componentType = component_type;
    accessor.type = type;
    accessor.count = count;
    gltf.accessors.push_back(accessor);
    return static_cast<int>(gltf.accessors.size() - 1);
}

Status check_gltf_extension(const std::string& path) {
    const std::string extension = lowercase(std::filesystem::path(path).extension().string());
    if (extension != ".glb" && extension != ".gltf")
        return Error{path + ": a glTF file must end in .glb (binary) or .gltf (JSON + .bin)"};
    return ok_status();
}

Result<std::uint64_t> write_document(const std::string& path, TreeDocument& document,
                                     const std::function<void(json&)>& edit) {
    if (Status s = check_gltf_extension(path); !s) return s.error();
    const std::filesystem::path target(path);
    const bool binary = lowercase(target.extension().string()) == ".glb";
    // tinygltf writes everything but the buffer (which it would copy, or base64-encode into the
    // JSON): serialise with the data swapped out, then write the data straight from the model.
    tinygltf::Model& gltf = document.gltf;
    std::vector<unsigned char> data;
    data.swap(gltf.buffers[0].data);
    std::ostringstream stream;
    const bool serialised =
        tinygltf::TinyGLTF().WriteGltfSceneToStream(&gltf, stream, false, false);
    data.swap(gltf.buffers[0].data);
    if (!serialised) return Error{path + ": tinygltf could not serialise the model"};
    json root = json::parse(stream.str(), nullptr, false);
    if (root.is_discarded() || !root.contains("buffers"))
        return Error{path + ": tinygltf wrote JSON that does not parse"};
    const std::vector<unsigned char>& bytes = gltf.buffers[0].data;
    root["buffers"][0] = json{{"byteLength", bytes.size()}};
    if (!document.extras.is_null()) root["extras"] = document.extras;

    std::filesystem::path bin_path = target;
    bin_path.replace_extension(".bin");
    if (!binary) root["buffers"][0]["uri"] = bin_path.filename().string();
    if (edit) edit(root);

    if (binary) {
        std::string json_chunk = root.dump();
        while (json_chunk.size() % 4 != 0)
            json_chunk += ' ';  // the spec pads the JSON chunk with spaces
        const std::uint64_t bin_size = padded_size(bytes.size());
        const std::uint64_t total = 12 + 8 + json_chunk.size() + 8 + bin_size;
        if (total > max_glb_bytes)
            return Error{text(path, ": the glTF binary would be ", total,
                              " bytes; a .glb holds at most 4 GiB (write fewer frames, or "
                              "use the cage encoding)")};
        AtomicFile file(path);
        {
            std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
            if (!out) return Error{path + ": cannot write: " + std::strerror(errno)};
            out.write("glTF", 4);
            put_u32(out, 2);
            put_u32(out, static_cast<std::uint32_t>(total));
            put_u32(out, static_cast<std::uint32_t>(json_chunk.size()));
            put_u32(out, 0x4E4F534Au);  // JSON
            out.write(json_chunk.data(), static_cast<std::streamsize>(json_chunk.size()));
            put_u32(out, static_cast<std::uint32_t>(bin_size));
            put_u32(out, 0x004E4942u);  // BIN
            if (Status s = write_bytes(out, file, bytes.data(), bytes.size()); !s) return s.error();
            const char zeros[4] = {0, 0, 0, 0};
            out.write(zeros, static_cast<std::streamsize>(bin_size - bytes.size()));
            out.flush();
            if (!out) return Error{path + ": write failed (disk full?)"};
        }
        if (Status s = file.commit(); !s) return s.error();
        return total;
    }
    const std::string json_text = root.dump(1) + "\n";
    AtomicFile bin_file(bin_path.string());
    AtomicFile gltf_file(path);
    for (const auto& [file, data_pointer, size] :
         {std::tuple{&bin_file, static_cast<const void*>(bytes.data()), bytes.size()},
          std::tuple{&gltf_file, static_cast<const void*>(json_text.data()), json_text.size()}}) {
        std::ofstream out(file->temp_path(), std::ios::binary | std::ios::trunc);
        if (!out) return Error{file->target() + ": cannot write: " + std::strerror(errno)};
        if (Status s = write_bytes(out, *file, data_pointer, size); !s) return s.error();
        out.flush();
        if (!out) return Error{file->target() + ": write failed (disk full?)"};
    }
    if (Status s = bin_file.commit(); !s) return s.error();
    if (Status s = gltf_file.commit(); !s) return s.error();
    return static_cast<std::uint64_t>(bytes.size() + json_text.size());
}

}  // namespace gltf_detail

namespace {

// =============================================================================================
// Reading.

Result<std::vector<unsigned char>> read_bytes(const std::string& path) {
    std::error_code code;
    if (!std::filesystem::exists(path, code)) return Error{path + ": no such file"};
    if (std::filesystem::is_directory(path, code)) return Error{path + ": is a folder, not a file"};
    std::ifstream in(path, std::ios::binary);
    if (!in) return Error{path + ": cannot open: " + std::strerror(errno)};
    std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(in)),
                                     std::istreambuf_iterator<char>());
    if (in.bad()) return Error{path + ": read failed"};
    return bytes;
}

// The GLB container, checked before tinygltf sees it: a truncated or garbled file says so.
Status check_glb_container(const std::vector<unsigned char>& bytes, const std::string& where) {
    const std::size_t size = bytes.size();
    if (size < 12) return Error{text(where, ": truncated glTF binary (", size, " bytes)")};
    const std::uint32_t version = read_u32(&bytes[4]);
    const std::uint32_t length = read_u32(&bytes[8]);
    if (version != 2)
        return Error{text(where, ": glTF binary version ", version, "; only version 2 is read")};
    if (length > size)
        return Error{text(where, ": truncated glTF binary: its header says ", length,
                          " bytes, the file has ", size)};
    if (length < 20) return Error{text(where, ": glTF binary without a JSON chunk")};
    std::size_t at = 12;
    for (int chunk = 0; at < length; ++chunk) {
        if (length - at < 8)
            return Error{text(where, ": glTF binary chunk ", chunk, " header is cut off")};
        const std::uint32_t chunk_length = read_u32(&bytes[at]);
        const std::uint32_t chunk_type = read_u32(&bytes[at + 4]);
        if (chunk_length > length - at - 8)
            return Error{text(where, ": glTF binary chunk ", chunk, " claims ", chunk_length,
                              " bytes, only ", length - at - 8, " remain (truncated?)")};
        if (chunk == 0 && chunk_type != 0x4E4F534Au)
            return Error{where + ": glTF binary does not start with a JSON chunk"};
        if (chunk == 1 && chunk_type != 0x004E4942u)
            return Error{where + ": glTF binary's second chunk is not BIN"};
        at += 8 + chunk_length;
    }
    return ok_status();
}

int component_count(int type) {
    switch (type) {
        case TINYGLTF_TYPE_SCALAR:
            return 1;
        case TINYGLTF_TYPE_VEC2:
            return 2;
        case TINYGLTF_TYPE_VEC3:
            return 3;
        case TINYGLTF_TYPE_VEC4:
            return 4;
        case TINYGLTF_TYPE_MAT2:
            return 4;
        case TINYGLTF_TYPE_MAT3:
            return 9;
        case TINYGLTF_TYPE_MAT4:
            return 16;
        default:
            return 0;
    }
}

int component_size(int component_type) {
    switch (component_type) {
        case TINYGLTF_COMPONENT_TYPE_BYTE:
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
            return 1;
        case TINYGLTF_COMPONENT_TYPE_SHORT:
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT:
            return 2;
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
        case TINYGLTF_COMPONENT_TYPE_FLOAT:
            return 4;
        default:
            return 0;
    }
}

// One component as double; normalized integers map to [0,1] or [−1,1] as the spec says.
double read_component(const unsigned char* p, int component_type, bool normalized) {
    switch (component_type) {
        case TINYGLTF_COMPONENT_TYPE_BYTE: {
            const auto v = static_cast<std::int8_t>(p[0]);
            return normalized ? std::max(static_cast<double>(v) / 127.0, -1.0) : v;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
            return normalized ? static_cast<double>(p[0]) / 255.0 : p[0];
        case TINYGLTF_COMPONENT_TYPE_SHORT: {
            std::int16_t v;
            std::memcpy(&v, p, 2);
            return normalized ? std::max(static_cast<double>(v) / 32767.0, -1.0) : v;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
            std::uint16_t v;
            std::memcpy(&v, p, 2);
            return normalized ? static_cast<double>(v) / 65535.0 : v;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
            return read_u32(p);
        case TINYGLTF_COMPONENT_TYPE_FLOAT: {
            float v;
            std::memcpy(&v, p, 4);
            return v;
        }
        default:
            return 0.0;
    }
}

// A bounds-checked window into a buffer: `count` elements of `element_size` bytes, `stride`
// apart, starting at `data`.
struct ByteWindow {
    const unsigned char* data = nullptr;
    std::size_t stride = 0;
};

Result<ByteWindow> view_window(const tinygltf::Model& gltf, int view_index, std::size_t offset,
                               std::size_t count, std::size_t element_size,
                               std::size_t element_alignment, bool allow_stride,
                               const std::string& label) {
    if (view_index < 0 || static_cast<std::size_t>(view_index) >= gltf.bufferViews.size())
        return Error{text(label, " names buffer view ", view_index, ", which does not exist (",
                          gltf.bufferViews.size(), " buffer views)")};
    const tinygltf::BufferView& view = gltf.bufferViews[view_index];
    if (view.buffer < 0 || static_cast<std::size_t>(view.buffer) >= gltf.buffers.size())
        return Error{text(label, ": buffer view ", view_index, " names buffer ", view.buffer,
                          ", which does not exist")};
    const tinygltf::Buffer& buffer = gltf.buffers[view.buffer];
    if (view.byteOffset > buffer.data.size() ||
        view.byteLength > buffer.data.size() - view.byteOffset)
        return Error{text(label, ": buffer view ", view_index, " (bytes ", view.byteOffset, "–",
                          view.byteOffset + view.byteLength, ") lies outside buffer ", view.buffer,
                          " (", buffer.data.size(), " bytes)")};
    const std::size_t stride =
        allow_stride && view.byteStride != 0 ? view.byteStride : element_size;
    if (stride < element_size)
        return Error{text(label, ": byte stride ", stride, " is smaller than one element (",
                          element_size, " bytes)")};
    if (element_alignment > 1 &&
        (offset % element_alignment != 0 || stride % element_alignment != 0))
        return Error{text(label, ": data is not aligned to its component size")};
    if (count > 0) {
        // offset + (count − 1)·stride + element_size ≤ byteLength, without overflow.
        const std::size_t available = view.byteLength;
        if (offset > available || element_size > available - offset ||
            (count - 1) > (available - offset - element_size) / stride)
            return Error{text(label, ": ", count, " elements of ", element_size,
                              " bytes from byte ", offset, " (stride ", stride,
                              ") overrun buffer view ", view_index, " (", view.byteLength,
                              " bytes)")};
    }
    return ByteWindow{buffer.data.data() + view.byteOffset + offset, stride};
}

// Accessor `index` as #count × components doubles (sparse substitution applied).
Result<std::vector<double>> read_accessor(const tinygltf::Model& gltf, int index,
                                          std::initializer_list<int> types,
                                          const std::string& label_in) {
    const std::string label = text(label_in, " (accessor ", index, ")");
    if (index < 0 || static_cast<std::size_t>(index) >= gltf.accessors.size())
        return Error{text(label_in, " names accessor ", index, ", which does not exist (",
                          gltf.accessors.size(), " accessors)")};
    const tinygltf::Accessor& accessor = gltf.accessors[index];
    if (std::find(types.begin(), types.end(), accessor.type) == types.end())
        return Error{text(label, " has the wrong type (", accessor.type, ")")};
    const int components = component_count(accessor.type);
    const int size = component_size(accessor.componentType);
    if (size == 0)
        return Error{text(label, " has an unknown component type ", accessor.componentType)};
    const std::size_t count = accessor.count;
    if (count > (std::size_t(1) << 31) / static_cast<std::size_t>(components))
        return Error{text(label, " claims ", count, " elements, too many to be real")};
    std::vector<double> values(count * static_cast<std::size_t>(components), 0.0);
    const std::size_t element = static_cast<std::size_t>(components * size);
    if (accessor.bufferView >= 0) {
        Result<ByteWindow> window =
            view_window(gltf, accessor.bufferView, accessor.byteOffset, count, element,
                        static_cast<std::size_t>(size), true, label);
        if (!window) return window.error();
        for (std::size_t i = 0; i < count; ++i)
            for (int k = 0; k < components; ++k)
                values[i * components + k] =
                    read_component(window->data + i * window->stride + k * size,
                                   accessor.componentType, accessor.normalized);
    } else if (!accessor.sparse.isSparse) {
        return Error{text(label, " has neither a buffer view nor sparse values")};
    }
    if (accessor.sparse.isSparse) {
        const auto sparse_count = static_cast<std::size_t>(std::max(accessor.sparse.count, 0));
        if (sparse_count > count)
            return Error{text(label, ": sparse count ", sparse_count, " exceeds count ", count)};
        const int index_type = accessor.sparse.indices.componentType;
        const int index_size = component_size(index_type);
        if (index_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
            index_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
            index_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
            return Error{text(label, ": sparse indices must be unsigned integers")};
        Result<ByteWindow> indices = view_window(
            gltf, accessor.sparse.indices.bufferView,
            static_cast<std::size_t>(std::max(accessor.sparse.indices.byteOffset, 0)), sparse_count,
            static_cast<std::size_t>(index_size), 1, false, label + " sparse indices");
        if (!indices) return indices.error();
        Result<ByteWindow> sparse_values =
            view_window(gltf, accessor.sparse.values.bufferView,
                        static_cast<std::size_t>(std::max(accessor.sparse.values.byteOffset, 0)),
                        sparse_count, element, 1, false, label + " sparse values");
        if (!sparse_values) return sparse_values.error();
        for (std::size_t s = 0; s < sparse_count; ++s) {
            const auto target = static_cast<std::size_t>(
                read_component(indices->data + s * indices->stride, index_type, false));
            if (target >= count)
                return Error{text(label, ": sparse index ", target, " out of range (", count, ")")};
            for (int k = 0; k < components; ++k)
                values[target * components + k] =
                    read_component(sparse_values->data + s * sparse_values->stride + k * size,
                                   accessor.componentType, accessor.normalized);
        }
    }
    return values;
}

bool is_leaf_material(const tinygltf::Material& material) {
    const std::string name = lowercase(material.name);
    for (const char* word : {"leaf", "leaves", "foliage", "needle", "frond"})
        if (name.find(word) != std::string::npos) return true;
    return material.alphaMode == "MASK" || material.alphaMode == "BLEND";
}

glm::dmat4 local_matrix(const tinygltf::Node& node) {
    if (node.matrix.size() == 16) {
        glm::dmat4 m(1.0);
        for (int c = 0; c < 4; ++c)
            for (int r = 0; r < 4; ++r)
                m[c][r] = node.matrix[static_cast<std::size_t>(4 * c + r)];
        return m;
    }
    glm::dmat4 m(1.0);
    if (node.translation.size() == 3)
        m[3] = glm::dvec4(node.translation[0], node.translation[1], node.translation[2], 1.0);
    glm::dmat4 rotation(1.0);
    if (node.rotation.size() == 4)
        rotation = glm::mat4_cast(
            glm::dquat(node.rotation[3], node.rotation[0], node.rotation[1], node.rotation[2]));
    glm::dmat4 scale(1.0);
    if (node.scale.size() == 3) {
        scale[0][0] = node.scale[0];
        scale[1][1] = node.scale[1];
        scale[2][2] = node.scale[2];
    }
    return m * rotation * scale;
}

bool is_identity(const glm::dmat4& m) {
    return m == glm::dmat4(1.0);
}

// What read_gltf collects per mesh primitive instance before the hierarchy is decided.
struct PrimitiveInstance {
    int node;
    int mesh;
    int primitive;
    std::size_t first_vertex;  // into the ImportedMesh
    std::size_t vertex_count;
    std::size_t first_triangle;  // into ImportedMesh::indices / 3
    std::size_t triangle_count;
    bool new_vertices;  // false: shares the vertices of an earlier primitive of this node
    std::optional<std::vector<double>> branch_ids;     // _BRANCH_ID per vertex, when present
    std::vector<std::array<std::uint32_t, 4>> joints;  // per vertex, strongest first (skins)
    std::vector<std::array<float, 4>> weights;
};

// treecage's own extras: the branch list, or nothing when the file does not have them.
Result<std::optional<json>> treecage_extras(const tinygltf::Model& gltf, const std::string& where) {
    if (gltf.extras_json_string.empty()) return std::optional<json>{};
    json extras = json::parse(gltf.extras_json_string, nullptr, false);
    if (extras.is_discarded() || !extras.is_object() || !extras.contains("treecage"))
        return std::optional<json>{};
    json ours = extras["treecage"];
    auto bad = [&](const std::string& what) { return Error{where + ": treecage extras: " + what}; };
    if (!ours.is_object()) return bad("not an object");
    if (!ours.contains("version") || ours["version"] != 1)
        return bad("version " + (ours.contains("version") ? ours["version"].dump() : "missing") +
                   " is not supported (this reader knows version 1)");
    if (!ours.contains("branches") || !ours["branches"].is_array() || ours["branches"].empty())
        return bad("\"branches\" must be a non-empty array");
    for (std::size_t b = 0; b < ours["branches"].size(); ++b) {
        const json& branch = ours["branches"][b];
        const std::string label = text("branch ", b, ": ");
        if (!branch.is_object()) return bad(label + "not an object");
        if (!branch.contains("name") || !branch["name"].is_string())
            return bad(label + "needs a string \"name\"");
        for (const char* key : {"parent", "order"})
            if (!branch.contains(key) || !branch[key].is_number_integer())
                return bad(label + "needs an integer \"" + key + "\"");
        if (!branch.contains("attach_parameter") || !branch["attach_parameter"].is_number())
            return bad(label + "needs a number \"attach_parameter\"");
        if (!branch.contains("skeleton") || !branch["skeleton"].is_array())
            return bad(label + "needs a \"skeleton\" array");
        for (const json& point : branch["skeleton"])
            if (!point.is_array() || point.size() != 4 ||
                !std::all_of(point.begin(), point.end(),
                             [](const json& v) { return v.is_number(); }))
                return bad(label + "skeleton points must be [x, y, z, radius]");
    }
    return std::optional<json>{std::move(ours)};
}

Branch branch_from_extras(const json& entry) {
    Branch branch;
    branch.name = entry["name"].get<std::string>();
    branch.parent = entry["parent"].get<std::int32_t>();
    branch.order = entry["order"].get<int>();
    branch.attach_parameter = entry["attach_parameter"].get<float>();
    for (const json& p : entry["skeleton"])
        branch.skeleton.push_back(
            {{p[0].get<float>(), p[1].get<float>(), p[2].get<float>()}, p[3].get<float>()});
    return branch;
}

// Reorders triangles (and restores vertex materials) as the extras' runs say; false when the
// runs do not fit what was read (then the file keeps the order it has).
bool apply_runs(const json& ours, const std::vector<PrimitiveInstance>& instances,
                ImportedMesh& mesh) {
    if (!ours.contains("triangle_runs") || !ours.contains("vertex_material_runs")) return false;
    const json& triangle_runs = ours["triangle_runs"];
    const json& material_runs = ours["vertex_material_runs"];
    if (!triangle_runs.is_array() || !material_runs.is_array()) return false;
    const int mesh_index = ours.value("mesh", 0);
    std::map<int, const PrimitiveInstance*> by_primitive;
    for (const PrimitiveInstance& instance : instances) {
        if (instance.mesh != mesh_index || by_primitive.contains(instance.primitive)) return false;
        by_primitive[instance.primitive] = &instance;
    }
    if (by_primitive.size() != instances.size()) return false;  // other meshes in the file
    std::map<int, std::size_t> taken;
    std::vector<std::uint32_t> reordered;
    reordered.reserve(mesh.indices.size());
    for (const json& run : triangle_runs) {
        if (!run.is_array() || run.size() != 2 || !run[0].is_number_integer() ||
            !run[1].is_number_integer())
            return false;
        const int primitive = run[0].get<int>();
        const auto count = run[1].get<std::int64_t>();
        auto found = by_primitive.find(primitive);
        if (found == by_primitive.end() || count < 0) return false;
        const PrimitiveInstance& instance = *found->second;
        std::size_t& used = taken[primitive];
        if (used + static_cast<std::size_t>(count) > instance.triangle_count) return false;
        const auto begin = mesh.indices.begin() +
                           static_cast<std::ptrdiff_t>(3 * (instance.first_triangle + used));
        reordered.insert(reordered.end(), begin, begin + 3 * count);
        used += static_cast<std::size_t>(count);
    }
    if (reordered.size() != mesh.indices.size()) return false;
    std::vector<Material> materials;
    materials.reserve(mesh.vertex_count());
    for (const json& run : material_runs) {
        if (!run.is_array() || run.size() != 2 || !run[0].is_number_integer() ||
            !run[1].is_number_integer() || run[1].get<std::int64_t>() < 0)
            return false;
        const Material m = run[0].get<int>() == 1 ? Material::leaf : Material::bark;
        materials.insert(materials.end(), static_cast<std::size_t>(run[1].get<std::int64_t>()), m);
        if (materials.size() > mesh.vertex_count()) return false;
    }
    if (materials.size() != mesh.vertex_count()) return false;
    mesh.indices = std::move(reordered);
    mesh.materials = std::move(materials);
    return true;
}

TreeModel with_mesh(const ImportedMesh& mesh) {
    TreeModel tree;
    tree.mesh.positions = mesh.positions;
    tree.mesh.normals = mesh.normals;
    tree.mesh.uvs = mesh.uvs;
    tree.mesh.indices = mesh.indices;
    tree.mesh.materials = mesh.materials;
    return tree;
}

}  // namespace

// =============================================================================================

Status save_tree_glb(const TreeModel& model, const std::string& path,
                     const GltfSaveOptions& options) {
    if (Status s = gltf_detail::check_gltf_extension(path); !s) return s;
    assert(!model.branches.empty() && !model.mesh.positions.empty());
    if (options.skin && model.branches.size() > 65535)
        return Error{text(path, ": a skin holds at most 65535 joints; the tree has ",
                          model.branches.size(), " branches")};
    gltf_detail::TreeDocument document = gltf_detail::build_tree_document(model, options);
    Result<std::uint64_t> written = gltf_detail::write_document(path, document);
    if (!written) return written.error();
    return ok_status();
}

Result<GltfContents> read_gltf(const std::string& path) {
    Result<std::vector<unsigned char>> file = read_bytes(path);
    if (!file) return file.error();
    const std::vector<unsigned char>& bytes = *file;
    if (bytes.empty()) return Error{path + ": the file is empty"};
    const bool binary = bytes.size() >= 4 && std::memcmp(bytes.data(), "glTF", 4) == 0;
    const std::string extension = lowercase(std::filesystem::path(path).extension().string());
    if (!binary && extension == ".glb")
        return Error{path + ": not a glTF binary (.glb): it does not start with 'glTF'"};
    if (binary)
        if (Status s = check_glb_container(bytes, path); !s) return s.error();
    if (bytes.size() > std::numeric_limits<unsigned int>::max())
        return Error{path + ": larger than 4 GiB, which glTF cannot be"};

    tinygltf::TinyGLTF loader;
    // Textures are not needed, and not decoding them keeps image decoders away from the file.
    loader.SetImageLoader([](tinygltf::Image*, const int, std::string*, std::string*, int, int,
                             const unsigned char*, int, void*) { return true; },
                          nullptr);
    loader.SetStoreOriginalJSONForExtrasAndExtensions(true);
    tinygltf::Model gltf;
    std::string error, warning;
    const std::string base_dir = std::filesystem::path(path).parent_path().string();
    const auto size = static_cast<unsigned int>(bytes.size());
    const bool loaded =
        binary ? loader.LoadBinaryFromMemory(&gltf, &error, &warning, bytes.data(), size, base_dir)
               : loader.LoadASCIIFromString(&gltf, &error, &warning,
                                            reinterpret_cast<const char*>(bytes.data()), size,
                                            base_dir);
    auto one_line = [](std::string s) {
        while (!s.empty() && (s.back() == '\n' || s.back() == ' '))
            s.pop_back();
        std::replace(s.begin(), s.end(), '\n', ';');
        return s;
    };
    if (!loaded)
        return Error{
            path + ": not a valid glTF file: " +
            (error.empty() ? std::string("tinygltf could not parse it") : one_line(error))};

    GltfContents contents;
    if (!warning.empty()) contents.notes.push_back("glTF reader: " + one_line(warning));
    for (const std::string& extension_name : gltf.extensionsRequired)
        if (extension_name == "KHR_draco_mesh_compression" ||
            extension_name == "EXT_meshopt_compression")
            return Error{path + ": needs " + extension_name +
                         ", compressed meshes are not supported; export without compression"};

    // Scene roots, then depth-first with world matrices.
    std::vector<int> roots;
    if (!gltf.scenes.empty()) {
        const int scene = gltf.defaultScene >= 0 &&
                                  static_cast<std::size_t>(gltf.defaultScene) < gltf.scenes.size()
                              ? gltf.defaultScene
                              : 0;
        roots = gltf.scenes[scene].nodes;
    } else {
        std::vector<bool> is_child(gltf.nodes.size(), false);
        for (const tinygltf::Node& node : gltf.nodes)
            for (int child : node.children)
                if (child >= 0 && static_cast<std::size_t>(child) < gltf.nodes.size())
                    is_child[child] = true;
        for (std::size_t n = 0; n < gltf.nodes.size(); ++n)
            if (!is_child[n]) roots.push_back(static_cast<int>(n));
    }
    std::vector<int> parent_of_node(gltf.nodes.size(), -1);
    std::vector<glm::dmat4> world(gltf.nodes.size(), glm::dmat4(1.0));
    std::vector<int> visit_order;
    std::vector<bool> visited(gltf.nodes.size(), false);
    {
        std::vector<std::pair<int, glm::dmat4>> stack;
        for (auto it = roots.rbegin(); it != roots.rend(); ++it)
            stack.emplace_back(*it, glm::dmat4(1.0));
        while (!stack.empty()) {
            const auto [node_index, parent_world] = stack.back();
            stack.pop_back();
            if (node_index < 0 || static_cast<std::size_t>(node_index) >= gltf.nodes.size())
                return Error{text(path, ": a scene or node names node ", node_index,
                                  ", which does not exist (", gltf.nodes.size(), " nodes)")};
            if (visited[node_index])
                return Error{text(path, ": node ", node_index,
                                  " appears twice in the scene (the node tree has a cycle or a "
                                  "shared child)")};
            visited[node_index] = true;
            const tinygltf::Node& node = gltf.nodes[node_index];
            world[node_index] = parent_world * local_matrix(node);
            visit_order.push_back(node_index);
            for (auto child = node.children.rbegin(); child != node.children.rend(); ++child) {
                if (*child >= 0 && static_cast<std::size_t>(*child) < gltf.nodes.size())
                    parent_of_node[*child] = node_index;
                stack.emplace_back(*child, world[node_index]);
            }
        }
    }

    ImportedMesh& mesh = contents.mesh;
    std::vector<bool> has_normal;
    std::vector<PrimitiveInstance> instances;
    std::map<std::string, std::uint32_t> group_of_name;
    std::set<int> skins_used;
    bool every_primitive_has_branch_ids = true;
    std::size_t skipped = 0;
    for (int node_index : visit_order) {
        const tinygltf::Node& node = gltf.nodes[node_index];
        if (node.mesh < 0) continue;
        if (static_cast<std::size_t>(node.mesh) >= gltf.meshes.size())
            return Error{text(path, ": node ", node_index, " names mesh ", node.mesh,
                              ", which does not exist (", gltf.meshes.size(), " meshes)")};
        const tinygltf::Mesh& gltf_mesh = gltf.meshes[node.mesh];
        const bool skinned = node.skin >= 0;
        if (skinned) {
            if (static_cast<std::size_t>(node.skin) >= gltf.skins.size())
                return Error{text(path, ": node ", node_index, " names skin ", node.skin,
                                  ", which does not exist")};
            skins_used.insert(node.skin);
        }
        // A skinned mesh's node transform is ignored (glTF spec): its joints place it.
        const glm::dmat4 transform = skinned ? glm::dmat4(1.0) : world[node_index];
        const bool identity = is_identity(transform);
        const glm::dmat3 normal_transform = glm::transpose(glm::inverse(glm::dmat3(transform)));
        const bool mirrored = glm::determinant(glm::dmat3(transform)) < 0.0;
        std::string group_name = !node.name.empty()        ? node.name
                                 : !gltf_mesh.name.empty() ? gltf_mesh.name
                                                           : text("node_", node_index);
        const std::uint32_t group =
            group_of_name.emplace(group_name, static_cast<std::uint32_t>(mesh.group_names.size()))
                .first->second;
        if (group == mesh.group_names.size()) mesh.group_names.push_back(group_name);
        std::map<std::vector<int>, std::size_t> vertices_of_attributes;  // shared vertex sets

        for (std::size_t p = 0; p < gltf_mesh.primitives.size(); ++p) {
            const tinygltf::Primitive& primitive = gltf_mesh.primitives[p];
            const std::string label = text(path, ": mesh ", node.mesh, " primitive ", p);
            const int mode = primitive.mode < 0 ? TINYGLTF_MODE_TRIANGLES : primitive.mode;
            if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
                mode != TINYGLTF_MODE_TRIANGLE_FAN) {
                ++skipped;
                continue;  // points and lines have no surface
            }
            auto attribute = [&](const char* name) {
                auto found = primitive.attributes.find(name);
                return found == primitive.attributes.end() ? -1 : found->second;
            };
            const int position_accessor = attribute("POSITION");
            if (position_accessor < 0) return Error{label + " has no POSITION attribute"};
            const std::vector<int> key = {position_accessor,       attribute("NORMAL"),
                                          attribute("TEXCOORD_0"), attribute("_BRANCH_ID"),
                                          attribute("JOINTS_0"),   attribute("WEIGHTS_0")};
            PrimitiveInstance instance{node_index, node.mesh, static_cast<int>(p), 0,  0, 0,
                                       0,          true,      std::nullopt,        {}, {}};
            if (auto shared = vertices_of_attributes.find(key);
                shared != vertices_of_attributes.end()) {
                const PrimitiveInstance& earlier = instances[shared->second];
                instance.first_vertex = earlier.first_vertex;
                instance.vertex_count = earlier.vertex_count;
                instance.branch_ids = earlier.branch_ids;
                instance.new_vertices = false;
            } else {
                Result<std::vector<double>> positions = read_accessor(
                    gltf, position_accessor, {TINYGLTF_TYPE_VEC3}, label + " POSITION");
                if (!positions) return positions.error();
                const std::size_t count = positions->size() / 3;
                instance.first_vertex = mesh.positions.size();
                instance.vertex_count = count;
                for (std::size_t v = 0; v < count; ++v) {
                    const glm::dvec3 local((*positions)[3 * v], (*positions)[3 * v + 1],
                                           (*positions)[3 * v + 2]);
                    const glm::vec3 p_world =
                        identity ? glm::vec3(local)
                                 : glm::vec3(glm::dvec3(transform * glm::dvec4(local, 1.0)));
                    if (!finite(p_world))
                        return Error{text(label, " POSITION: vertex ", v,
                                          " has a NaN or infinite coordinate")};
                    mesh.positions.push_back(p_world);
                }
                mesh.normals.resize(mesh.positions.size(), glm::vec3(0.0f));
                has_normal.resize(mesh.positions.size(), false);
                mesh.uvs.resize(mesh.positions.size(), glm::vec2(0.0f));
                mesh.materials.resize(mesh.positions.size(), Material::bark);
                mesh.groups.resize(mesh.positions.size(), group);
                if (int a = attribute("NORMAL"); a >= 0) {
                    Result<std::vector<double>> normals =
                        read_accessor(gltf, a, {TINYGLTF_TYPE_VEC3}, label + " NORMAL");
                    if (!normals) return normals.error();
                    if (normals->size() != 3 * count)
                        return Error{text(label, ": NORMAL has ", normals->size() / 3,
                                          " entries, POSITION ", count)};
                    for (std::size_t v = 0; v < count; ++v) {
                        const glm::dvec3 local((*normals)[3 * v], (*normals)[3 * v + 1],
                                               (*normals)[3 * v + 2]);
                        glm::vec3 n = glm::vec3(local);
                        if (!identity) {
                            const glm::dvec3 turned = normal_transform * local;
                            const double length = glm::length(turned);
                            n = glm::vec3(length > 0.0 ? turned / length : turned);
                        }
                        if (!finite(n))
                            return Error{text(label, " NORMAL: vertex ", v,
                                              " has a NaN or infinite normal")};
                        mesh.normals[instance.first_vertex + v] = n;
                        has_normal[instance.first_vertex + v] = true;
                    }
                }
                if (int a = attribute("TEXCOORD_0"); a >= 0) {
                    Result<std::vector<double>> uvs =
                        read_accessor(gltf, a, {TINYGLTF_TYPE_VEC2}, label + " TEXCOORD_0");
                    if (!uvs) return uvs.error();
                    if (uvs->size() != 2 * count)
                        return Error{text(label, ": TEXCOORD_0 has ", uvs->size() / 2,
                                          " entries, POSITION ", count)};
                    for (std::size_t v = 0; v < count; ++v) {
                        const glm::vec2 uv(static_cast<float>((*uvs)[2 * v]),
                                           static_cast<float>((*uvs)[2 * v + 1]));
                        if (!std::isfinite(uv.x) || !std::isfinite(uv.y))
                            return Error{
                                text(label, " TEXCOORD_0: vertex ", v, " is NaN or infinite")};
                        mesh.uvs[instance.first_vertex + v] = uv;
                    }
                }
                if (int a = attribute("_BRANCH_ID"); a >= 0) {
                    Result<std::vector<double>> ids =
                        read_accessor(gltf, a, {TINYGLTF_TYPE_SCALAR}, label + " _BRANCH_ID");
                    if (!ids) return ids.error();
                    if (ids->size() != count)
                        return Error{text(label, ": _BRANCH_ID has ", ids->size(),
                                          " entries, POSITION ", count)};
                    instance.branch_ids = std::move(*ids);
                }
                if (skinned) {
                    // Every JOINTS_n/WEIGHTS_n set; a vertex keeps its four strongest joints.
                    instance.joints.assign(count, {0, 0, 0, 0});
                    instance.weights.assign(count, {0.0f, 0.0f, 0.0f, 0.0f});
                    for (int set = 0;; ++set) {
                        const int joints_accessor = attribute(text("JOINTS_", set).c_str());
                        const int weights_accessor = attribute(text("WEIGHTS_", set).c_str());
                        if (joints_accessor < 0 || weights_accessor < 0) break;
                        Result<std::vector<double>> joints =
                            read_accessor(gltf, joints_accessor, {TINYGLTF_TYPE_VEC4},
                                          text(label, " JOINTS_", set));
                        if (!joints) return joints.error();
                        Result<std::vector<double>> weights =
                            read_accessor(gltf, weights_accessor, {TINYGLTF_TYPE_VEC4},
                                          text(label, " WEIGHTS_", set));
                        if (!weights) return weights.error();
                        if (joints->size() != 4 * count || weights->size() != 4 * count)
                            return Error{text(label, ": JOINTS_", set, "/WEIGHTS_", set,
                                              " do not have one entry per vertex")};
                        for (std::size_t v = 0; v < count; ++v)
                            for (int k = 0; k < 4; ++k) {
                                const double w = (*weights)[4 * v + k];
                                const double j = (*joints)[4 * v + k];
                                if (!std::isfinite(w) || w < 0.0)
                                    return Error{text(label, " WEIGHTS_", set, ": vertex ", v,
                                                      " has a negative or non-finite weight")};
                                // A joint index read from a float accessor can be anything.
                                if (!(j >= 0.0) || !(j < 4294967296.0) || j != std::floor(j))
                                    return Error{text(label, " JOINTS_", set, ": vertex ", v,
                                                      " has joint index ", j,
                                                      ", not a non-negative integer")};
                                // Insert into the vertex's strongest four.
                                auto& js = instance.joints[v];
                                auto& ws = instance.weights[v];
                                int slot = 4;
                                while (slot > 0 && ws[slot - 1] < static_cast<float>(w))
                                    --slot;
                                if (slot == 4 || w == 0.0) continue;
                                for (int m = 3; m > slot; --m) {
                                    js[m] = js[m - 1];
                                    ws[m] = ws[m - 1];
                                }
                                js[slot] = static_cast<std::uint32_t>(j);
                                ws[slot] = static_cast<float>(w);
                            }
                    }
                }
                vertices_of_attributes.emplace(key, instances.size());
            }
            if (!instance.branch_ids) every_primitive_has_branch_ids = false;

            // Indices, checked against this primitive's vertex count.
            std::vector<std::uint32_t> local;
            if (primitive.indices >= 0) {
                if (static_cast<std::size_t>(primitive.indices) >= gltf.accessors.size())
                    return Error{text(label, " names index accessor ", primitive.indices,
                                      ", which does not exist")};
                const int type = gltf.accessors[primitive.indices].componentType;
                if (type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
                    type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
                    type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
                    return Error{label + " indices must be unsigned integers"};
                Result<std::vector<double>> read = read_accessor(
                    gltf, primitive.indices, {TINYGLTF_TYPE_SCALAR}, label + " indices");
                if (!read) return read.error();
                local.reserve(read->size());
                for (std::size_t i = 0; i < read->size(); ++i) {
                    const double index = (*read)[i];
                    if (index >= static_cast<double>(instance.vertex_count))
                        return Error{text(label, " indices: index ", i, " is ",
                                          static_cast<std::uint64_t>(index), ", out of range (",
                                          instance.vertex_count, " vertices)")};
                    local.push_back(static_cast<std::uint32_t>(index));
                }
            } else {
                local.resize(instance.vertex_count);
                std::iota(local.begin(), local.end(), 0u);
            }
            std::vector<std::uint32_t> triangles;
            if (mode == TINYGLTF_MODE_TRIANGLES) {
                if (local.size() % 3 != 0)
                    return Error{text(label, ": ", local.size(),
                                      " indices is not a whole number of triangles")};
                triangles = std::move(local);
            } else {
                for (std::size_t i = 2; i < local.size(); ++i) {
                    std::array<std::uint32_t, 3> t =
                        mode == TINYGLTF_MODE_TRIANGLE_FAN
                            ? std::array<std::uint32_t, 3>{local[0], local[i - 1], local[i]}
                        : i % 2 == 0
                            ? std::array<std::uint32_t, 3>{local[i - 2], local[i - 1], local[i]}
                            : std::array<std::uint32_t, 3>{local[i - 1], local[i - 2], local[i]};
                    triangles.insert(triangles.end(), t.begin(), t.end());
                }
            }
            if (mirrored)
                for (std::size_t t = 0; t + 2 < triangles.size(); t += 3)
                    std::swap(triangles[t + 1], triangles[t + 2]);
            const bool leaf =
                primitive.material >= 0 &&
                static_cast<std::size_t>(primitive.material) < gltf.materials.size() &&
                is_leaf_material(gltf.materials[primitive.material]);
            instance.first_triangle = mesh.indices.size() / 3;
            instance.triangle_count = triangles.size() / 3;
            for (std::uint32_t index : triangles) {
                const auto vertex = static_cast<std::uint32_t>(instance.first_vertex + index);
                mesh.indices.push_back(vertex);
                if (leaf) mesh.materials[vertex] = Material::leaf;
            }
            instances.push_back(std::move(instance));
        }
    }
    if (skipped > 0)
        contents.notes.push_back(text("skipped ", skipped, " point or line primitives"));
    if (mesh.indices.empty())
        return Error{path + ": the mesh is empty (no triangles in the scene)"};
    if (std::find(has_normal.begin(), has_normal.end(), false) != has_normal.end()) {
        Mesh computed;
        computed.positions = mesh.positions;
        computed.indices = mesh.indices;
        compute_vertex_normals(computed);
        for (std::size_t v = 0; v < mesh.positions.size(); ++v)
            if (!has_normal[v]) mesh.normals[v] = computed.normals[v];
    }
    if (mesh.group_names.size() <= 1) {
        // One node is no grouping.
        mesh.groups.clear();
        mesh.group_names.clear();
    }
    if (Status valid = check_imported_mesh(mesh, path); !valid) return valid.error();

    // (1a) treecage's own extras: the exact hierarchy and branch ids.
    Result<std::optional<json>> ours = treecage_extras(gltf, path);
    if (!ours) return ours.error();
    if (ours->has_value() && !every_primitive_has_branch_ids)
        contents.notes.push_back(
            "treecage extras ignored: not every primitive has the _BRANCH_ID attribute");
    if (ours->has_value() && every_primitive_has_branch_ids) {
        const json& extras = **ours;
        TreeModel tree = with_mesh(mesh);
        for (const json& entry : extras["branches"])
            tree.branches.push_back(branch_from_extras(entry));
        tree.mesh.branch_ids.resize(mesh.vertex_count());
        for (const PrimitiveInstance& instance : instances) {
            if (!instance.new_vertices) continue;
            for (std::size_t v = 0; v < instance.vertex_count; ++v) {
                const double id = (*instance.branch_ids)[v];
                if (!(id >= 0.0) || id != std::floor(id) ||
                    id >= static_cast<double>(tree.branches.size()))
                    return Error{text(path, ": mesh ", instance.mesh, " primitive ",
                                      instance.primitive, " _BRANCH_ID: vertex ", v, " has ", id,
                                      ", not a branch (the extras name ", tree.branches.size(),
                                      ")")};
                tree.mesh.branch_ids[instance.first_vertex + v] = static_cast<std::uint32_t>(id);
            }
        }
        ImportedMesh ordered = mesh;
        if (apply_runs(extras, instances, ordered)) {
            tree.mesh.indices = ordered.indices;
            tree.mesh.materials = ordered.materials;
        } else {
            contents.notes.push_back("treecage extras: triangle order kept as read");
        }
        contents.hierarchy = GltfContents::Hierarchy::treecage_extras;
        contents.tree = std::move(tree);
        return contents;
    }

    // (1b) A skin: joints are branches.
    if (skins_used.size() > 1) {
        contents.notes.push_back(
            text("the meshes use ", skins_used.size(), " different skins; skins ignored"));
        return contents;
    }
    if (skins_used.empty()) return contents;
    const int skin_index = *skins_used.begin();
    const tinygltf::Skin& skin = gltf.skins[skin_index];
    const std::string skin_label = text(path, ": skin ", skin_index);
    if (skin.joints.empty()) return Error{skin_label + " has no joints"};
    std::map<int, std::uint32_t> joint_of_node;
    for (std::size_t j = 0; j < skin.joints.size(); ++j) {
        const int node = skin.joints[j];
        if (node < 0 || static_cast<std::size_t>(node) >= gltf.nodes.size())
            return Error{
                text(skin_label, " joint ", j, " names node ", node, ", which does not exist")};
        if (!joint_of_node.emplace(node, static_cast<std::uint32_t>(j)).second)
            return Error{text(skin_label, " lists node ", node, " twice")};
    }
    std::vector<glm::dmat4> inverse_bind(skin.joints.size(), glm::dmat4(1.0));
    if (skin.inverseBindMatrices >= 0) {
        Result<std::vector<double>> matrices =
            read_accessor(gltf, skin.inverseBindMatrices, {TINYGLTF_TYPE_MAT4},
                          skin_label + " inverseBindMatrices");
        if (!matrices) return matrices.error();
        if (matrices->size() < 16 * skin.joints.size())
            return Error{skin_label + " has fewer inverse bind matrices than joints"};
        for (std::size_t j = 0; j < skin.joints.size(); ++j)
            for (int c = 0; c < 4; ++c)
                for (int r = 0; r < 4; ++r)
                    inverse_bind[j][c][r] =
                        (*matrices)[16 * j + static_cast<std::size_t>(4 * c + r)];
    }
    const std::size_t joint_count = skin.joints.size();
    std::vector<glm::dmat4> skinning(joint_count);
    std::vector<glm::vec3> joint_position(joint_count);
    for (std::size_t j = 0; j < joint_count; ++j) {
        skinning[j] = world[skin.joints[j]] * inverse_bind[j];
        joint_position[j] = glm::vec3(world[skin.joints[j]][3]);
    }
    // Parent joint: the nearest ancestor node that is a joint of this skin.
    std::vector<std::int32_t> joint_parent(joint_count, Branch::no_parent);
    for (std::size_t j = 0; j < joint_count; ++j)
        for (int at = parent_of_node[skin.joints[j]], steps = 0;
             at >= 0 && steps <= static_cast<int>(gltf.nodes.size());
             at = parent_of_node[at], ++steps)
            if (auto found = joint_of_node.find(at); found != joint_of_node.end()) {
                joint_parent[j] = static_cast<std::int32_t>(found->second);
                break;
            }

    // Each vertex: its strongest joint; skinned to the rest pose (identity when the skeleton
    // stands in its bind pose). Vertices of unskinned meshes below a joint node ride that joint.
    TreeModel tree = with_mesh(mesh);
    std::vector<std::int64_t> joint_of_vertex(mesh.vertex_count(), -1);
    std::size_t unweighted = 0;
    for (const PrimitiveInstance& instance : instances) {
        if (!instance.new_vertices) continue;
        const tinygltf::Node& node = gltf.nodes[instance.node];
        if (node.skin == skin_index) {
            for (std::size_t v = 0; v < instance.vertex_count; ++v) {
                const std::size_t vertex = instance.first_vertex + v;
                const auto& js = instance.joints[v];
                const auto& ws = instance.weights[v];
                if (!(ws[0] > 0.0f)) {
                    ++unweighted;
                    continue;
                }
                for (int k = 0; k < 4; ++k)
                    if (ws[k] > 0.0f && js[k] >= joint_count)
                        return Error{text(path, ": mesh ", instance.mesh, " primitive ",
                                          instance.primitive, " JOINTS: vertex ", v, " uses joint ",
                                          js[k], ", the skin has ", joint_count)};
                joint_of_vertex[vertex] = js[0];
                glm::dmat4 blend(0.0);
                double total = 0.0;
                for (int k = 0; k < 4; ++k) {
                    if (!(ws[k] > 0.0f)) continue;
                    blend += static_cast<double>(ws[k]) * skinning[js[k]];
                    total += static_cast<double>(ws[k]);
                }
                blend /= total;
                if (blend != glm::dmat4(1.0)) {
                    tree.mesh.positions[vertex] =
                        glm::vec3(blend * glm::dvec4(glm::dvec3(mesh.positions[vertex]), 1.0));
                    const glm::dvec3 n = glm::transpose(glm::inverse(glm::dmat3(blend))) *
                                         glm::dvec3(mesh.normals[vertex]);
                    if (glm::length(n) > 0.0)
                        tree.mesh.normals[vertex] = glm::vec3(glm::normalize(n));
                }
            }
        } else {
            for (int at = instance.node, steps = 0;
                 at >= 0 && steps <= static_cast<int>(gltf.nodes.size());
                 at = parent_of_node[at], ++steps)
                if (auto found = joint_of_node.find(at); found != joint_of_node.end()) {
                    for (std::size_t v = 0; v < instance.vertex_count; ++v)
                        joint_of_vertex[instance.first_vertex + v] = found->second;
                    break;
                }
        }
    }
    // Skeletons: fitted to each joint's vertices, starting at the end nearer the joint.
    std::vector<std::vector<std::uint32_t>> vertices_of_joint(joint_count);
    for (std::size_t v = 0; v < joint_of_vertex.size(); ++v)
        if (joint_of_vertex[v] >= 0)
            vertices_of_joint[joint_of_vertex[v]].push_back(static_cast<std::uint32_t>(v));
    std::vector<std::vector<std::uint32_t>> triangles_of_joint(joint_count);
    for (std::size_t t = 0; t + 2 < tree.mesh.indices.size(); t += 3) {
        const std::int64_t j = joint_of_vertex[tree.mesh.indices[t]];
        if (j >= 0 && joint_of_vertex[tree.mesh.indices[t + 1]] == j &&
            joint_of_vertex[tree.mesh.indices[t + 2]] == j)
            triangles_of_joint[j].insert(
                triangles_of_joint[j].end(),
                tree.mesh.indices.begin() + static_cast<std::ptrdiff_t>(t),
                tree.mesh.indices.begin() + static_cast<std::ptrdiff_t>(t + 3));
    }
    std::vector<std::vector<SkeletonPoint>> skeletons(joint_count);
    for (std::size_t j = 0; j < joint_count; ++j) {
        if (!vertices_of_joint[j].empty()) {
            skeletons[j] = fit_skeleton(tree.mesh.positions, tree.mesh.normals,
                                        triangles_of_joint[j], vertices_of_joint[j]);
            if (glm::distance(skeletons[j].back().position, joint_position[j]) <
                glm::distance(skeletons[j].front().position, joint_position[j]))
                std::reverse(skeletons[j].begin(), skeletons[j].end());
        } else {
            // No vertices: a bone from the joint towards its children (or onwards from its parent).
            glm::vec3 tip = joint_position[j] + glm::vec3(0.0f, 1e-3f, 0.0f);
            glm::vec3 sum(0.0f);
            int children = 0;
            for (std::size_t c = 0; c < joint_count; ++c)
                if (joint_parent[c] == static_cast<std::int32_t>(j)) {
                    sum += joint_position[c];
                    ++children;
                }
            if (children > 0 &&
                glm::distance(sum / static_cast<float>(children), joint_position[j]) > 0.0f)
                tip = sum / static_cast<float>(children);
            skeletons[j] = {{joint_position[j], 0.0f}, {tip, 0.0f}};
        }
    }
    // One trunk: the root joint with the most vertices; other roots hang on the nearest branch.
    std::vector<std::uint32_t> roots_of_skin;
    for (std::size_t j = 0; j < joint_count; ++j)
        if (joint_parent[j] == Branch::no_parent)
            roots_of_skin.push_back(static_cast<std::uint32_t>(j));
    const std::uint32_t trunk = *std::max_element(
        roots_of_skin.begin(), roots_of_skin.end(), [&](std::uint32_t a, std::uint32_t b) {
            return vertices_of_joint[a].size() < vertices_of_joint[b].size();
        });
    for (std::uint32_t root : roots_of_skin) {
        if (root == trunk) continue;
        std::int32_t best = static_cast<std::int32_t>(trunk);
        float best_gap = std::numeric_limits<float>::max();
        for (std::size_t j = 0; j < joint_count; ++j) {
            bool below_root = false;
            for (std::int32_t at = static_cast<std::int32_t>(j); at != Branch::no_parent;
                 at = joint_parent[at])
                if (at == static_cast<std::int32_t>(root)) below_root = true;
            if (below_root) continue;
            const float gap =
                distance_to_skeleton(skeletons[j], skeletons[root].front().position).gap();
            if (gap < best_gap) {
                best_gap = gap;
                best = static_cast<std::int32_t>(j);
            }
        }
        joint_parent[root] = best;
        contents.notes.push_back(text("skin root joint '", gltf.nodes[skin.joints[root]].name,
                                      "' hangs on the joint nearest its base"));
    }
    // Parents first.
    std::vector<std::uint32_t> visit = {trunk};
    std::vector<std::uint32_t> branch_of_joint(joint_count, 0);
    for (std::size_t k = 0; k < visit.size(); ++k) {
        branch_of_joint[visit[k]] = static_cast<std::uint32_t>(k);
        for (std::size_t c = 0; c < joint_count; ++c)
            if (joint_parent[c] == static_cast<std::int32_t>(visit[k]))
                visit.push_back(static_cast<std::uint32_t>(c));
    }
    std::set<std::string> names;
    for (std::uint32_t j : visit) {
        Branch branch;
        branch.name = gltf.nodes[skin.joints[j]].name;
        if (branch.name.empty()) branch.name = text("joint_", j);
        for (int suffix = 2; !names.insert(branch.name).second; ++suffix)
            branch.name = text(gltf.nodes[skin.joints[j]].name, "_", suffix);
        branch.skeleton = skeletons[j];
        if (joint_parent[j] != Branch::no_parent) {
            branch.parent = static_cast<std::int32_t>(branch_of_joint[joint_parent[j]]);
            branch.order = tree.branches[branch.parent].order + 1;
            branch.attach_parameter = distance_to_skeleton(tree.branches[branch.parent].skeleton,
                                                           branch.skeleton.front().position)
                                          .parameter;
        }
        tree.branches.push_back(std::move(branch));
    }
    // Vertices with no joint (zero weights, unskinned meshes outside the skeleton): nearest bark.
    std::vector<glm::vec3> orphans;
    for (std::size_t v = 0; v < joint_of_vertex.size(); ++v)
        if (joint_of_vertex[v] < 0) orphans.push_back(tree.mesh.positions[v]);
    const std::vector<std::uint32_t> nearest = nearest_branch_surface(tree.branches, orphans);
    tree.mesh.branch_ids.resize(mesh.vertex_count());
    for (std::size_t v = 0, orphan = 0; v < joint_of_vertex.size(); ++v)
        tree.mesh.branch_ids[v] =
            joint_of_vertex[v] >= 0 ? branch_of_joint[joint_of_vertex[v]] : nearest[orphan++];
    if (!orphans.empty())
        contents.notes.push_back(text(orphans.size(), " vertices have no joint (", unweighted,
                                      " with zero weights); they went to the nearest branch"));
    contents.hierarchy = GltfContents::Hierarchy::skin;
    contents.tree = std::move(tree);
    return contents;
}

}  // namespace treecage
