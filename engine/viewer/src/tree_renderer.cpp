// The tree's GPU side. Layout (docs/viewer.md):
//   attribute 0  vec3   base position: the binding's rest position (GPU deformation) or the
//                       CPU's deformed position (set_positions), from one of two buffers
//   attribute 1  float  material (0 bark, 1 leaf)
//   attribute 2  uvec2  (first, count): the vertex's run of (control, weight) entries
//   texture buffer R32UI  weight_controls: control index of every entry
//   texture buffer R32F   weights: weight of every entry
//   texture buffer R32F   controls: #K×3 floats, updated every frame (glBufferSubData)
// A vertex's chain can hold more weights than GL 3.3's 16 attributes could carry (24 for a
// depth-3 rig of boxes, 4·(S+1) per level with S segments), hence the entries in buffers.
//   attribute 3  vec3   normal of the current frame (set_normals: the CPU deformer's), for
//                       smooth shading; flat shading takes the deformed surface's facet normal
//                       from the screen-space derivatives of the world position instead.

#include "treecage/viewer/tree_renderer.hpp"

#include "treecage/viewer/camera_controller.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>

#include <epoxy/gl.h>
#include <glm/ext/matrix_clip_space.hpp>
#include <glm/ext/matrix_transform.hpp>
#include <glm/gtc/type_ptr.hpp>
#include <glm/mat4x4.hpp>

namespace treecage {
namespace {

constexpr const char* tree_vertex_shader = R"(#version 330 core
layout(location = 0) in vec3 base_position;
layout(location = 1) in float material;
layout(location = 2) in uvec2 weight_range;
layout(location = 3) in vec3 normal_in;
uniform samplerBuffer controls;
uniform samplerBuffer weights;
uniform usamplerBuffer weight_controls;
uniform bool deform;
uniform mat4 view_projection;
out vec3 world_position;
out vec3 vertex_normal;
flat out float leaf;
void main() {
    vertex_normal = normal_in;
    vec3 p = base_position;
    if (deform) {
        vec3 offset = vec3(0.0);
        for (uint i = 0u; i < weight_range.y; ++i) {
            int entry = int(weight_range.x + i);
            int k = 3 * int(texelFetch(weight_controls, entry).r);
            vec3 control = vec3(texelFetch(controls, k).r, texelFetch(controls, k + 1).r,
                                texelFetch(controls, k + 2).r);
            offset += texelFetch(weights, entry).r * control;
        }
        p += offset;
    }
    world_position = p;
    leaf = material;
    gl_Position = view_projection * vec4(p, 1.0);
}
)";

// Shared lighting: colours arrive sRGB, light in linear, leave sRGB.
constexpr const char* lighting_functions = R"(
uniform vec3 light_direction;
uniform vec3 sky_colour;
uniform vec3 ground_colour;
vec3 to_linear(vec3 c) { return pow(c, vec3(2.2)); }
vec3 to_srgb(vec3 c) { return pow(clamp(c, 0.0, 1.0), vec3(1.0 / 2.2)); }
vec3 shade(vec3 albedo_srgb, vec3 n, vec3 view_direction) {
    vec3 albedo = to_linear(albedo_srgb);
    if (dot(n, view_direction) > 0.0) n = -n;  // two-sided: the side facing the eye
    float sun = max(dot(n, light_direction), 0.0);
    float up = 0.5 + 0.5 * n.y;
    vec3 ambient = mix(to_linear(ground_colour) * 0.6, to_linear(sky_colour), up);
    return to_srgb(albedo * (0.85 * sun + 0.45 * ambient));
}
)";

constexpr const char* tree_fragment_shader_body = R"(
in vec3 world_position;
in vec3 vertex_normal;
flat in float leaf;
uniform vec3 bark_colour;
uniform vec3 leaf_colour;
uniform vec3 eye;
uniform bool smooth_normals;
out vec4 colour;
void main() {
    vec3 facet = cross(dFdx(world_position), dFdy(world_position));
    // Smooth: the interpolated vertex normal (a degenerate one falls back to the facet's).
    bool interpolated = smooth_normals && dot(vertex_normal, vertex_normal) > 1e-12;
    vec3 n = normalize(interpolated ? vertex_normal : facet);
    vec3 view_direction = normalize(world_position - eye);
    // Bark is one-sided: near the silhouette an interpolated normal may lean away from the
    // eye; bend it to the rim instead of letting shade() turn it round (leaves are two-sided).
    if (interpolated && leaf < 0.5) {
        vec3 bent = n - max(dot(n, view_direction), 0.0) * view_direction;
        n = dot(bent, bent) > 1e-8 ? normalize(bent) : normalize(facet);
    }
    vec3 albedo = leaf > 0.5 ? leaf_colour : bark_colour;
    colour = vec4(shade(albedo, n, view_direction), 1.0);
}
)";

constexpr const char* ground_vertex_shader = R"(#version 330 core
layout(location = 0) in vec2 corner;
uniform vec3 centre;
uniform float radius;
uniform mat4 view_projection;
out vec3 world_position;
void main() {
    world_position = centre + radius * vec3(corner.x, 0.0, corner.y);
    gl_Position = view_projection * vec4(world_position, 1.0);
}
)";

constexpr const char* ground_fragment_shader_body = R"(
in vec3 world_position;
uniform vec3 centre;
uniform float radius;
uniform float tile;
uniform vec3 eye;
uniform vec3 horizon_colour;
uniform vec3 base_colour;
out vec4 colour;
void main() {
    vec2 cell = floor((world_position.xz - centre.xz) / tile);
    float checker = mod(cell.x + cell.y, 2.0) < 0.5 ? 1.0 : 0.93;
    vec3 shaded = shade(base_colour * checker, vec3(0.0, 1.0, 0.0), normalize(world_position - eye));
    float fade = smoothstep(0.35 * radius, radius, length(world_position.xz - centre.xz));
    colour = vec4(mix(shaded, horizon_colour, fade), 1.0);
}
)";

constexpr const char* sky_vertex_shader = R"(#version 330 core
out float height;
void main() {
    vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    height = corner.y * 0.5;
    gl_Position = vec4(corner * 2.0 - 1.0, 1.0, 1.0);
}
)";

constexpr const char* sky_fragment_shader = R"(#version 330 core
in float height;
uniform vec3 top_colour;
uniform vec3 horizon_colour;
out vec4 colour;
void main() { colour = vec4(mix(horizon_colour, top_colour, clamp(height, 0.0, 1.0)), 1.0); }
)";

constexpr const char* line_vertex_shader = R"(#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 colour_in;
uniform mat4 view_projection;
uniform float point_size;
out vec3 line_colour;
void main() {
    line_colour = colour_in;
    gl_PointSize = point_size;
    gl_Position = view_projection * vec4(position, 1.0);
}
)";

constexpr const char* line_fragment_shader = R"(#version 330 core
in vec3 line_colour;
uniform float opacity;
uniform bool round_points;
out vec4 colour;
void main() {
    if (round_points && length(gl_PointCoord - vec2(0.5)) > 0.5) discard;
    colour = vec4(line_colour, opacity);
}
)";

Result<GLuint> compile_shader(GLenum stage, const std::string& source, const char* name) {
    const GLuint shader = glCreateShader(stage);
    const char* text = source.c_str();
    glShaderSource(shader, 1, &text, nullptr);
    glCompileShader(shader);
    GLint compiled = GL_FALSE;
    glGetShaderiv(shader, GL_COMPILE_STATUS, &compiled);
    if (compiled == GL_TRUE) return shader;
    std::array<char, 4096> log{};
    glGetShaderInfoLog(shader, static_cast<GLsizei>(log.size()), nullptr, log.data());
    glDeleteShader(shader);
    return Error{std::string("GL shader '") + name + "' does not compile: " + log.data()};
}

// Links a program; `feedback_varying` (or null) is captured by transform feedback.
Result<GLuint> link_program(const std::string& vertex, const std::string& fragment,
                            const char* name, const char* feedback_varying = nullptr) {
    Result<GLuint> vs = compile_shader(GL_VERTEX_SHADER, vertex, name);
    if (!vs) return vs.error();
    Result<GLuint> fs = compile_shader(GL_FRAGMENT_SHADER, fragment, name);
    if (!fs) {
        glDeleteShader(*vs);
        return fs.error();
    }
    const GLuint program = glCreateProgram();
    glAttachShader(program, *vs);
    glAttachShader(program, *fs);
    if (feedback_varying != nullptr)
        glTransformFeedbackVaryings(program, 1, &feedback_varying, GL_INTERLEAVED_ATTRIBS);
    glLinkProgram(program);
    glDeleteShader(*vs);
    glDeleteShader(*fs);
    GLint linked = GL_FALSE;
    glGetProgramiv(program, GL_LINK_STATUS, &linked);
    if (linked == GL_TRUE) return program;
    std::array<char, 4096> log{};
    glGetProgramInfoLog(program, static_cast<GLsizei>(log.size()), nullptr, log.data());
    glDeleteProgram(program);
    return Error{std::string("GL program '") + name + "' does not link: " + log.data()};
}

GLsizeiptr bytes_of(std::size_t count, std::size_t size) {
    return static_cast<GLsizeiptr>(count * size);
}

// A texture buffer: a buffer object and the texture that views it.
struct TextureBuffer {
    GLuint buffer = 0;
    GLuint texture = 0;

    void create(GLenum format, GLsizeiptr bytes, const void* data, GLenum usage) {
        if (buffer == 0) glGenBuffers(1, &buffer);
        if (texture == 0) glGenTextures(1, &texture);
        glBindBuffer(GL_TEXTURE_BUFFER, buffer);
        glBufferData(GL_TEXTURE_BUFFER, std::max<GLsizeiptr>(bytes, 4), data, usage);
        glBindTexture(GL_TEXTURE_BUFFER, texture);
        glTexBuffer(GL_TEXTURE_BUFFER, format, buffer);
        glBindBuffer(GL_TEXTURE_BUFFER, 0);
        glBindTexture(GL_TEXTURE_BUFFER, 0);
    }
    void destroy() {
        if (texture != 0) glDeleteTextures(1, &texture);
        if (buffer != 0) glDeleteBuffers(1, &buffer);
        texture = buffer = 0;
    }
};

glm::vec3 unit_or(glm::vec3 v, glm::vec3 fallback) {
    const float length = std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z);
    return length > 0.0f && std::isfinite(length) ? v / length : fallback;
}

}  // namespace

struct TreeRenderer::State {
    GLuint tree_program = 0, ground_program = 0, sky_program = 0, line_program = 0;
    GLuint tree_vao = 0, ground_vao = 0, sky_vao = 0, line_vao = 0, point_vao = 0;
    GLuint rest_buffer = 0, cpu_position_buffer = 0, material_buffer = 0, range_buffer = 0;
    GLuint index_buffer = 0, ground_buffer = 0, line_buffer = 0, point_buffer = 0;
    GLuint normal_buffer = 0;
    GLuint feedback_buffer = 0;
    TextureBuffer weights, weight_controls, controls;
    // Offscreen target: multisampled colour + depth, resolved into a single-sample colour.
    GLuint msaa_fbo = 0, msaa_colour = 0, msaa_depth = 0, resolve_fbo = 0, resolve_colour = 0;
    int target_width = 0, target_height = 0;

    std::size_t vertex_count = 0;
    std::size_t control_count = 0;  // 0: no binding
    GLsizei bark_index_count = 0, leaf_index_count = 0;
    GLsizei line_vertex_count = 0, point_count = 0;
    bool deform = false;
    bool has_normals = false;  // the normal buffer holds this frame's normals
    glm::vec3 bounds_centre{0.0f};
    float bounds_radius = 1.0f;
    std::vector<glm::vec3> point_scratch;  // interleaved point + colour, reused

    void release_tree() {
        const GLuint buffers[] = {rest_buffer,  cpu_position_buffer, material_buffer, range_buffer,
                                  index_buffer, feedback_buffer,     normal_buffer};
        for (GLuint b : buffers)
            if (b != 0) glDeleteBuffers(1, &b);
        rest_buffer = cpu_position_buffer = material_buffer = range_buffer = index_buffer = 0;
        feedback_buffer = normal_buffer = 0;
        has_normals = false;
        weights.destroy();
        weight_controls.destroy();
        controls.destroy();
    }

    void release_target() {
        if (msaa_fbo != 0) glDeleteFramebuffers(1, &msaa_fbo);
        if (resolve_fbo != 0) glDeleteFramebuffers(1, &resolve_fbo);
        const GLuint renderbuffers[] = {msaa_colour, msaa_depth, resolve_colour};
        for (GLuint r : renderbuffers)
            if (r != 0) glDeleteRenderbuffers(1, &r);
        msaa_fbo = resolve_fbo = msaa_colour = msaa_depth = resolve_colour = 0;
        target_width = target_height = 0;
    }

    ~State() {
        release_tree();
        release_target();
        const GLuint programs[] = {tree_program, ground_program, sky_program, line_program};
        for (GLuint p : programs)
            if (p != 0) glDeleteProgram(p);
        const GLuint arrays[] = {tree_vao, ground_vao, sky_vao, line_vao, point_vao};
        for (GLuint a : arrays)
            if (a != 0) glDeleteVertexArrays(1, &a);
        const GLuint buffers[] = {ground_buffer, line_buffer, point_buffer};
        for (GLuint b : buffers)
            if (b != 0) glDeleteBuffers(1, &b);
    }

    // Points attribute 0 of the tree's vertex array at the rest or the CPU position buffer.
    void bind_position_source(bool gpu) const {
        glBindVertexArray(tree_vao);
        glBindBuffer(GL_ARRAY_BUFFER, gpu ? rest_buffer : cpu_position_buffer);
        glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
        glBindBuffer(GL_ARRAY_BUFFER, 0);
        glBindVertexArray(0);
    }

    void bind_tree_textures() const {
        glActiveTexture(GL_TEXTURE0);
        glBindTexture(GL_TEXTURE_BUFFER, controls.texture);
        glActiveTexture(GL_TEXTURE1);
        glBindTexture(GL_TEXTURE_BUFFER, weights.texture);
        glActiveTexture(GL_TEXTURE2);
        glBindTexture(GL_TEXTURE_BUFFER, weight_controls.texture);
        glActiveTexture(GL_TEXTURE0);
    }
};

namespace {

void set_uniform(GLuint program, const char* name, glm::vec3 value) {
    glUniform3f(glGetUniformLocation(program, name), value.x, value.y, value.z);
}
void set_uniform(GLuint program, const char* name, float value) {
    glUniform1f(glGetUniformLocation(program, name), value);
}
void set_uniform(GLuint program, const char* name, int value) {
    glUniform1i(glGetUniformLocation(program, name), value);
}
void set_uniform(GLuint program, const char* name, const glm::mat4& value) {
    glUniformMatrix4fv(glGetUniformLocation(program, name), 1, GL_FALSE, glm::value_ptr(value));
}

}  // namespace

TreeRenderer::TreeRenderer(std::unique_ptr<State> state) : state_(std::move(state)) {}
TreeRenderer::TreeRenderer(TreeRenderer&&) noexcept = default;
TreeRenderer& TreeRenderer::operator=(TreeRenderer&&) noexcept = default;
TreeRenderer::~TreeRenderer() = default;

Result<TreeRenderer> TreeRenderer::create() {
    if (epoxy_gl_version() < 33)
        return Error{"OpenGL 3.3 or newer is needed (this context has " +
                     std::to_string(epoxy_gl_version() / 10) + "." +
                     std::to_string(epoxy_gl_version() % 10) + ")"};
    auto state = std::make_unique<State>();
    const std::string lit_header = std::string("#version 330 core\n") + lighting_functions;
    Result<GLuint> tree = link_program(tree_vertex_shader, lit_header + tree_fragment_shader_body,
                                       "tree", "world_position");
    if (!tree) return tree.error();
    state->tree_program = *tree;
    Result<GLuint> ground =
        link_program(ground_vertex_shader, lit_header + ground_fragment_shader_body, "ground");
    if (!ground) return ground.error();
    state->ground_program = *ground;
    Result<GLuint> sky = link_program(sky_vertex_shader, sky_fragment_shader, "sky");
    if (!sky) return sky.error();
    state->sky_program = *sky;
    Result<GLuint> lines = link_program(line_vertex_shader, line_fragment_shader, "lines");
    if (!lines) return lines.error();
    state->line_program = *lines;

    glUseProgram(state->tree_program);
    set_uniform(state->tree_program, "controls", 0);
    set_uniform(state->tree_program, "weights", 1);
    set_uniform(state->tree_program, "weight_controls", 2);
    glUseProgram(0);

    glGenVertexArrays(1, &state->tree_vao);
    glGenVertexArrays(1, &state->sky_vao);
    // Ground: one quad of corners (±1, ±1), scaled in the shader.
    glGenVertexArrays(1, &state->ground_vao);
    glGenBuffers(1, &state->ground_buffer);
    const float corners[] = {-1.0f, -1.0f, 1.0f, -1.0f, 1.0f, 1.0f, -1.0f, 1.0f};
    glBindVertexArray(state->ground_vao);
    glBindBuffer(GL_ARRAY_BUFFER, state->ground_buffer);
    glBufferData(GL_ARRAY_BUFFER, sizeof(corners), corners, GL_STATIC_DRAW);
    glEnableVertexAttribArray(0);
    glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
    // Lines and points: interleaved position + colour.
    for (auto [vao, buffer] : {std::pair{&state->line_vao, &state->line_buffer},
                               std::pair{&state->point_vao, &state->point_buffer}}) {
        glGenVertexArrays(1, vao);
        glGenBuffers(1, buffer);
        glBindVertexArray(*vao);
        glBindBuffer(GL_ARRAY_BUFFER, *buffer);
        glEnableVertexAttribArray(0);
        glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), nullptr);
        glEnableVertexAttribArray(1);
        glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float),
                              reinterpret_cast<const void*>(3 * sizeof(float)));
    }
    glBindVertexArray(0);
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    if (const GLenum error = glGetError(); error != GL_NO_ERROR)
        return Error{"GL error " + std::to_string(error) + " while setting up the renderer"};
    return TreeRenderer(std::move(state));
}

Status TreeRenderer::set_tree(const Mesh& mesh, const Binding* binding) {
    State& s = *state_;
    const std::size_t n = mesh.vertex_count();
    if (mesh.materials.size() != n)
        return Error{"tree renderer: " + std::to_string(mesh.materials.size()) + " materials for " +
                     std::to_string(n) + " vertices"};
    if (mesh.indices.size() % 3 != 0)
        return Error{"tree renderer: index count " + std::to_string(mesh.indices.size()) +
                     " is not a multiple of 3"};
    for (std::uint32_t index : mesh.indices)
        if (index >= n)
            return Error{"tree renderer: index " + std::to_string(index) + " out of range (" +
                         std::to_string(n) + " vertices)"};
    if (binding != nullptr && binding->vertex_count() != n)
        return Error{"tree renderer: the binding has " + std::to_string(binding->vertex_count()) +
                     " vertices, the mesh " + std::to_string(n)};

    // Weight entries, rest positions and (first, count) runs, built once here.
    std::vector<float> rest(3 * n);
    std::vector<std::uint32_t> ranges(2 * n, 0);
    std::vector<std::uint32_t> entry_controls;
    std::vector<float> entry_weights;
    if (binding != nullptr) {
        const std::size_t most = std::max<std::size_t>(binding->max_weights_per_vertex(), 1);
        std::vector<std::uint32_t> controls(most);
        std::vector<float> weights(most);
        entry_controls.reserve(n * std::min<std::size_t>(most, 32));
        entry_weights.reserve(entry_controls.capacity());
        for (std::uint32_t v = 0; v < n; ++v) {
            binding->rest_position(v, std::span<float, 3>(rest.data() + 3 * std::size_t{v}, 3));
            const std::size_t count = binding->vertex_weights(v, controls, weights);
            ranges[2 * v] = static_cast<std::uint32_t>(entry_controls.size());
            ranges[2 * v + 1] = static_cast<std::uint32_t>(count);
            entry_controls.insert(entry_controls.end(), controls.begin(),
                                  controls.begin() + static_cast<std::ptrdiff_t>(count));
            entry_weights.insert(entry_weights.end(), weights.begin(),
                                 weights.begin() + static_cast<std::ptrdiff_t>(count));
        }
        GLint limit = 0;
        glGetIntegerv(GL_MAX_TEXTURE_BUFFER_SIZE, &limit);
        const std::size_t largest = std::max(entry_weights.size(), 3 * binding->control_count());
        if (largest > static_cast<std::size_t>(limit))
            return Error{"tree renderer: " + std::to_string(largest) +
                         " weight entries exceed the GPU's texture buffer limit of " +
                         std::to_string(limit) + " texels"};
    } else {
        for (std::size_t v = 0; v < n; ++v)
            for (int c = 0; c < 3; ++c)
                rest[3 * v + static_cast<std::size_t>(c)] = mesh.positions[v][c];
    }
    std::vector<float> materials(n);
    for (std::size_t v = 0; v < n; ++v)
        materials[v] = mesh.materials[v] == Material::leaf ? 1.0f : 0.0f;
    // Bark triangles first (drawn one-sided), then leaves (two-sided, can be hidden).
    std::vector<std::uint32_t> indices;
    indices.reserve(mesh.indices.size());
    for (int pass = 0; pass < 2; ++pass)
        for (std::size_t t = 0; t < mesh.indices.size(); t += 3) {
            const bool leaf = mesh.materials[mesh.indices[t]] == Material::leaf;
            if (leaf == (pass == 1))
                indices.insert(indices.end(), mesh.indices.begin() + static_cast<std::ptrdiff_t>(t),
                               mesh.indices.begin() + static_cast<std::ptrdiff_t>(t + 3));
        }
    std::size_t bark_indices = 0;
    for (std::size_t t = 0; t < mesh.indices.size(); t += 3)
        if (mesh.materials[mesh.indices[t]] != Material::leaf) bark_indices += 3;

    s.release_tree();
    glBindVertexArray(s.tree_vao);
    glGenBuffers(1, &s.rest_buffer);
    glBindBuffer(GL_ARRAY_BUFFER, s.rest_buffer);
    glBufferData(GL_ARRAY_BUFFER, bytes_of(rest.size(), sizeof(float)), rest.data(),
                 GL_STATIC_DRAW);
    glGenBuffers(1, &s.cpu_position_buffer);
    glBindBuffer(GL_ARRAY_BUFFER, s.cpu_position_buffer);
    glBufferData(GL_ARRAY_BUFFER, bytes_of(rest.size(), sizeof(float)), rest.data(),
                 GL_DYNAMIC_DRAW);
    glEnableVertexAttribArray(0);
    glGenBuffers(1, &s.material_buffer);
    glBindBuffer(GL_ARRAY_BUFFER, s.material_buffer);
    glBufferData(GL_ARRAY_BUFFER, bytes_of(n, sizeof(float)), materials.data(), GL_STATIC_DRAW);
    glEnableVertexAttribArray(1);
    glVertexAttribPointer(1, 1, GL_FLOAT, GL_FALSE, 0, nullptr);
    // Normals: the mesh's own at rest (zero where it has none: flat shading until set_normals).
    std::vector<float> normals(3 * n, 0.0f);
    s.has_normals = mesh.normals.size() == n;
    if (s.has_normals)
        for (std::size_t v = 0; v < n; ++v)
            for (int c = 0; c < 3; ++c)
                normals[3 * v + static_cast<std::size_t>(c)] = mesh.normals[v][c];
    glGenBuffers(1, &s.normal_buffer);
    glBindBuffer(GL_ARRAY_BUFFER, s.normal_buffer);
    glBufferData(GL_ARRAY_BUFFER, bytes_of(normals.size(), sizeof(float)), normals.data(),
                 GL_DYNAMIC_DRAW);
    glEnableVertexAttribArray(3);
    glVertexAttribPointer(3, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
    glGenBuffers(1, &s.range_buffer);
    glBindBuffer(GL_ARRAY_BUFFER, s.range_buffer);
    glBufferData(GL_ARRAY_BUFFER, bytes_of(ranges.size(), sizeof(std::uint32_t)), ranges.data(),
                 GL_STATIC_DRAW);
    glEnableVertexAttribArray(2);
    glVertexAttribIPointer(2, 2, GL_UNSIGNED_INT, 0, nullptr);
    glGenBuffers(1, &s.index_buffer);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, s.index_buffer);
    glBufferData(GL_ELEMENT_ARRAY_BUFFER, bytes_of(indices.size(), sizeof(std::uint32_t)),
                 indices.data(), GL_STATIC_DRAW);
    glBindVertexArray(0);
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, 0);

    s.weights.create(GL_R32F, bytes_of(entry_weights.size(), sizeof(float)), entry_weights.data(),
                     GL_STATIC_DRAW);
    s.weight_controls.create(GL_R32UI, bytes_of(entry_controls.size(), sizeof(std::uint32_t)),
                             entry_controls.data(), GL_STATIC_DRAW);
    s.control_count = binding != nullptr ? binding->control_count() : 0;
    const std::vector<float> zeros(3 * s.control_count, 0.0f);
    s.controls.create(GL_R32F, bytes_of(zeros.size(), sizeof(float)), zeros.data(),
                      GL_DYNAMIC_DRAW);

    s.vertex_count = n;
    s.bark_index_count = static_cast<GLsizei>(bark_indices);
    s.leaf_index_count = static_cast<GLsizei>(indices.size() - bark_indices);
    s.deform = binding != nullptr;
    s.bind_position_source(s.deform);
    const Bounds bounds = mesh_bounds(mesh);
    s.bounds_centre = 0.5f * (bounds.min + bounds.max);
    s.bounds_radius = std::max(0.5f * glm::length(bounds.extent()), 0.1f);
    if (const GLenum error = glGetError(); error != GL_NO_ERROR)
        return Error{"tree renderer: GL error " + std::to_string(error) + " while uploading " +
                     std::to_string(n) + " vertices (out of GPU memory?)"};
    return ok_status();
}

Status TreeRenderer::set_controls(std::span<const float> controls) {
    State& s = *state_;
    if (s.control_count == 0) return Error{"tree renderer: no binding, so no GPU deformation"};
    if (controls.size() != 3 * s.control_count)
        return Error{"tree renderer: " + std::to_string(controls.size()) + " control floats, " +
                     "expected " + std::to_string(3 * s.control_count)};
    glBindBuffer(GL_TEXTURE_BUFFER, s.controls.buffer);
    glBufferSubData(GL_TEXTURE_BUFFER, 0, bytes_of(controls.size(), sizeof(float)),
                    controls.data());
    glBindBuffer(GL_TEXTURE_BUFFER, 0);
    if (!s.deform) s.bind_position_source(true);
    s.deform = true;
    s.has_normals = false;  // until set_normals() gives this frame's
    return ok_status();
}

Status TreeRenderer::set_positions(std::span<const float> positions) {
    State& s = *state_;
    if (positions.size() != 3 * s.vertex_count)
        return Error{"tree renderer: " + std::to_string(positions.size()) + " position floats, " +
                     "expected " + std::to_string(3 * s.vertex_count)};
    glBindBuffer(GL_ARRAY_BUFFER, s.cpu_position_buffer);
    glBufferSubData(GL_ARRAY_BUFFER, 0, bytes_of(positions.size(), sizeof(float)),
                    positions.data());
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    if (s.deform) s.bind_position_source(false);
    s.deform = false;
    s.has_normals = false;  // until set_normals() gives this frame's
    return ok_status();
}

Status TreeRenderer::set_normals(std::span<const float> normals) {
    State& s = *state_;
    if (normals.size() != 3 * s.vertex_count)
        return Error{"tree renderer: " + std::to_string(normals.size()) + " normal floats, " +
                     "expected " + std::to_string(3 * s.vertex_count)};
    glBindBuffer(GL_ARRAY_BUFFER, s.normal_buffer);
    glBufferSubData(GL_ARRAY_BUFFER, 0, bytes_of(normals.size(), sizeof(float)), normals.data());
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    s.has_normals = true;
    return ok_status();
}

float TreeRenderer::scene_radius() const {
    return state_->bounds_radius;
}

namespace {

// Interleaves positions and colours into `scratch` and uploads them into `buffer`.
GLsizei upload_coloured(GLuint buffer, std::span<const glm::vec3> positions,
                        std::span<const glm::vec3> colours, glm::vec3 default_colour,
                        std::vector<glm::vec3>& scratch) {
    scratch.resize(2 * positions.size());
    for (std::size_t i = 0; i < positions.size(); ++i) {
        scratch[2 * i] = positions[i];
        scratch[2 * i + 1] = i < colours.size() ? colours[i] : default_colour;
    }
    glBindBuffer(GL_ARRAY_BUFFER, buffer);
    glBufferData(GL_ARRAY_BUFFER, bytes_of(scratch.size(), sizeof(glm::vec3)), scratch.data(),
                 GL_STREAM_DRAW);
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    return static_cast<GLsizei>(positions.size());
}

}  // namespace

void TreeRenderer::set_lines(std::span<const glm::vec3> positions,
                             std::span<const glm::vec3> colours) {
    State& s = *state_;
    s.line_vertex_count = upload_coloured(s.line_buffer, positions.first(positions.size() & ~1u),
                                          colours, glm::vec3(1.0f, 0.78f, 0.1f), s.point_scratch);
}

void TreeRenderer::set_points(std::span<const glm::vec3> positions) {
    State& s = *state_;
    s.point_count =
        upload_coloured(s.point_buffer, positions, {}, glm::vec3(1.0f), s.point_scratch);
}

void TreeRenderer::draw(const DrawSettings& settings) const {
    const State& s = *state_;
    glViewport(0, 0, settings.width, settings.height);
    glClearColor(settings.sky_horizon_colour.x, settings.sky_horizon_colour.y,
                 settings.sky_horizon_colour.z, 1.0f);
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    const glm::mat4 matrix = view_projection_matrix(
        settings.camera, static_cast<float>(settings.width) / static_cast<float>(settings.height),
        s.bounds_radius);
    const glm::vec3 light = unit_or(settings.light_direction, glm::vec3(0.0f, 1.0f, 0.0f));

    // Sky: a gradient behind everything.
    glDisable(GL_DEPTH_TEST);
    glDisable(GL_CULL_FACE);
    glUseProgram(s.sky_program);
    set_uniform(s.sky_program, "top_colour", settings.sky_top_colour);
    set_uniform(s.sky_program, "horizon_colour", settings.sky_horizon_colour);
    glBindVertexArray(s.sky_vao);
    glDrawArrays(GL_TRIANGLES, 0, 3);

    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    const auto set_lighting = [&](GLuint program) {
        set_uniform(program, "light_direction", light);
        set_uniform(program, "sky_colour", settings.sky_top_colour);
        set_uniform(program, "ground_colour", settings.ground_colour);
        set_uniform(program, "view_projection", matrix);
        set_uniform(program, "eye", settings.camera.eye);
    };
    if (settings.ground_plane) {
        glUseProgram(s.ground_program);
        set_lighting(s.ground_program);
        const float radius = 12.0f * s.bounds_radius;
        set_uniform(s.ground_program, "centre",
                    glm::vec3(s.bounds_centre.x, settings.ground_height, s.bounds_centre.z));
        set_uniform(s.ground_program, "radius", radius);
        set_uniform(s.ground_program, "tile", std::max(0.25f * s.bounds_radius, 0.05f));
        set_uniform(s.ground_program, "horizon_colour", settings.sky_horizon_colour);
        set_uniform(s.ground_program, "base_colour", settings.ground_colour);
        glBindVertexArray(s.ground_vao);
        glDrawArrays(GL_TRIANGLE_FAN, 0, 4);
    }
    if (s.vertex_count > 0) {
        glUseProgram(s.tree_program);
        set_lighting(s.tree_program);
        set_uniform(s.tree_program, "deform", s.deform ? 1 : 0);
        set_uniform(s.tree_program, "bark_colour", settings.bark_colour);
        set_uniform(s.tree_program, "leaf_colour", settings.leaf_colour);
        set_uniform(s.tree_program, "smooth_normals",
                    settings.smooth_shading && s.has_normals ? 1 : 0);
        s.bind_tree_textures();
        glBindVertexArray(s.tree_vao);
        if (settings.show_bark && s.bark_index_count > 0) {
            glEnable(GL_CULL_FACE);
            glCullFace(GL_BACK);
            glDrawElements(GL_TRIANGLES, s.bark_index_count, GL_UNSIGNED_INT, nullptr);
            glDisable(GL_CULL_FACE);
        }
        if (settings.show_leaves && s.leaf_index_count > 0)
            glDrawElements(
                GL_TRIANGLES, s.leaf_index_count, GL_UNSIGNED_INT,
                reinterpret_cast<const void*>(sizeof(std::uint32_t) *
                                              static_cast<std::size_t>(s.bark_index_count)));
    }
    glEnable(GL_BLEND);
    glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
    glUseProgram(s.line_program);
    set_uniform(s.line_program, "view_projection", matrix);
    set_uniform(s.line_program, "round_points", 0);
    set_uniform(s.line_program, "point_size", 1.0f);
    if (settings.show_lines && s.line_vertex_count > 0) {
        // Hidden parts faintly (x-ray), visible parts fully.
        glBindVertexArray(s.line_vao);
        glDepthMask(GL_FALSE);
        glDepthFunc(GL_GREATER);
        set_uniform(s.line_program, "opacity", 0.3f);
        glDrawArrays(GL_LINES, 0, s.line_vertex_count);
        glDepthFunc(GL_LEQUAL);
        set_uniform(s.line_program, "opacity", 1.0f);
        glDrawArrays(GL_LINES, 0, s.line_vertex_count);
        glDepthMask(GL_TRUE);
        glDepthFunc(GL_LESS);
    }
    if (settings.show_points && s.point_count > 0) {
        glDisable(GL_DEPTH_TEST);
        glEnable(GL_PROGRAM_POINT_SIZE);
        glBindVertexArray(s.point_vao);
        set_uniform(s.line_program, "round_points", 1);
        set_uniform(s.line_program, "point_size", settings.point_size_pixels);
        set_uniform(s.line_program, "opacity", 1.0f);
        glVertexAttrib3f(1, settings.point_colour.x, settings.point_colour.y,
                         settings.point_colour.z);
        glDisableVertexAttribArray(1);
        glDrawArrays(GL_POINTS, 0, s.point_count);
        glEnableVertexAttribArray(1);
        glDisable(GL_PROGRAM_POINT_SIZE);
        glEnable(GL_DEPTH_TEST);
    }
    glDisable(GL_BLEND);
    glBindVertexArray(0);
    glUseProgram(0);
}

Result<Image> TreeRenderer::render_image(const DrawSettings& settings) {
    State& s = *state_;
    if (settings.width < 1 || settings.width > 8192 || settings.height < 1 ||
        settings.height > 8192)
        return Error{"picture size " + std::to_string(settings.width) + "x" +
                     std::to_string(settings.height) + " is outside 1–8192"};
    if (s.target_width != settings.width || s.target_height != settings.height) {
        s.release_target();
        GLint max_samples = 0;
        glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
        const GLsizei samples = std::min<GLint>(4, max_samples);
        glGenRenderbuffers(1, &s.msaa_colour);
        glBindRenderbuffer(GL_RENDERBUFFER, s.msaa_colour);
        glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, GL_RGBA8, settings.width,
                                         settings.height);
        glGenRenderbuffers(1, &s.msaa_depth);
        glBindRenderbuffer(GL_RENDERBUFFER, s.msaa_depth);
        glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, GL_DEPTH_COMPONENT24,
                                         settings.width, settings.height);
        glGenFramebuffers(1, &s.msaa_fbo);
        glBindFramebuffer(GL_FRAMEBUFFER, s.msaa_fbo);
        glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER,
                                  s.msaa_colour);
        glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER,
                                  s.msaa_depth);
        const GLenum msaa_status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
        glGenRenderbuffers(1, &s.resolve_colour);
        glBindRenderbuffer(GL_RENDERBUFFER, s.resolve_colour);
        glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, settings.width, settings.height);
        glGenFramebuffers(1, &s.resolve_fbo);
        glBindFramebuffer(GL_FRAMEBUFFER, s.resolve_fbo);
        glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER,
                                  s.resolve_colour);
        const GLenum resolve_status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
        glBindFramebuffer(GL_FRAMEBUFFER, 0);
        glBindRenderbuffer(GL_RENDERBUFFER, 0);
        if (msaa_status != GL_FRAMEBUFFER_COMPLETE || resolve_status != GL_FRAMEBUFFER_COMPLETE) {
            s.release_target();
            return Error{"the GL driver rejects an offscreen framebuffer of " +
                         std::to_string(settings.width) + "x" + std::to_string(settings.height)};
        }
        s.target_width = settings.width;
        s.target_height = settings.height;
    }
    glBindFramebuffer(GL_FRAMEBUFFER, s.msaa_fbo);
    draw(settings);
    glBindFramebuffer(GL_READ_FRAMEBUFFER, s.msaa_fbo);
    glBindFramebuffer(GL_DRAW_FRAMEBUFFER, s.resolve_fbo);
    glBlitFramebuffer(0, 0, settings.width, settings.height, 0, 0, settings.width, settings.height,
                      GL_COLOR_BUFFER_BIT, GL_NEAREST);
    glBindFramebuffer(GL_READ_FRAMEBUFFER, s.resolve_fbo);
    Image image;
    image.width = settings.width;
    image.height = settings.height;
    image.pixels.resize(3 * static_cast<std::size_t>(settings.width) * settings.height);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glReadPixels(0, 0, settings.width, settings.height, GL_RGB, GL_UNSIGNED_BYTE,
                 image.pixels.data());
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    if (const GLenum error = glGetError(); error != GL_NO_ERROR)
        return Error{"GL error " + std::to_string(error) + " while rendering a picture"};
    // GL's rows are bottom to top; an Image's top to bottom.
    const std::size_t row = 3 * static_cast<std::size_t>(settings.width);
    for (int y = 0; y < settings.height / 2; ++y)
        std::swap_ranges(
            image.pixels.begin() + static_cast<std::ptrdiff_t>(row * y),
            image.pixels.begin() + static_cast<std::ptrdiff_t>(row * (y + 1)),
            image.pixels.begin() + static_cast<std::ptrdiff_t>(row * (settings.height - 1 - y)));
    return image;
}

Status TreeRenderer::read_back_positions(std::vector<float>& positions) {
    State& s = *state_;
    positions.assign(3 * s.vertex_count, 0.0f);
    if (s.vertex_count == 0) return ok_status();
    const GLsizeiptr bytes = bytes_of(positions.size(), sizeof(float));
    if (s.feedback_buffer == 0) {
        glGenBuffers(1, &s.feedback_buffer);
        glBindBuffer(GL_TRANSFORM_FEEDBACK_BUFFER, s.feedback_buffer);
        glBufferData(GL_TRANSFORM_FEEDBACK_BUFFER, bytes, nullptr, GL_STREAM_READ);
    }
    glUseProgram(s.tree_program);
    set_uniform(s.tree_program, "deform", s.deform ? 1 : 0);
    set_uniform(s.tree_program, "view_projection", glm::mat4(1.0f));
    s.bind_tree_textures();
    glBindVertexArray(s.tree_vao);
    glBindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, s.feedback_buffer);
    glEnable(GL_RASTERIZER_DISCARD);
    glBeginTransformFeedback(GL_POINTS);
    glDrawArrays(GL_POINTS, 0, static_cast<GLsizei>(s.vertex_count));
    glEndTransformFeedback();
    glDisable(GL_RASTERIZER_DISCARD);
    glBindBuffer(GL_TRANSFORM_FEEDBACK_BUFFER, s.feedback_buffer);
    glGetBufferSubData(GL_TRANSFORM_FEEDBACK_BUFFER, 0, bytes, positions.data());
    glBindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, 0);
    glBindVertexArray(0);
    glUseProgram(0);
    if (const GLenum error = glGetError(); error != GL_NO_ERROR)
        return Error{"GL error " + std::to_string(error) + " during transform feedback"};
    return ok_status();
}

std::size_t TreeRenderer::vertex_count() const {
    return state_->vertex_count;
}

bool TreeRenderer::gpu_deformation() const {
    return state_->deform;
}

}  // namespace treecage
