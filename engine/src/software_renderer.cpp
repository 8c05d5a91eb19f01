#include "treecage/engine/software_renderer.hpp"

#include <omp.h>
#include <stb_image_write.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <numbers>

#include <glm/exponential.hpp>
#include <glm/geometric.hpp>
#include <glm/vec4.hpp>

#include "treecage/engine/atomic_file.hpp"

namespace treecage {
namespace {

// Tiles are squares of this many pixels; a tile's samples are rasterised, shaded, overlaid and
// resolved by one thread in triangle order, which is what makes the output independent of the
// thread count.
constexpr int tile_pixels = 32;
// Vertices snap to 1/256 sample: exact integer edge functions, so neighbouring triangles share
// their edges without cracks or double hits.
constexpr float subpixel_scale = 256.0f;
constexpr std::int64_t half_sample = 128;
// Triangles reaching farther than this many half-frames from the centre are clipped, which keeps
// the fixed-point coordinates and their products in range.
constexpr float guard_band = 4.0f;
constexpr int max_image_side = 16384;
constexpr std::uint32_t no_triangle = std::numeric_limits<std::uint32_t>::max();
// Depth keys: larger is nearer (1/depth for the camera, −distance for the sun).
constexpr float empty_key = -std::numeric_limits<float>::infinity();

bool is_finite(glm::vec3 v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

float srgb_to_linear(float c) {
    c = std::clamp(c, 0.0f, 1.0f);
    return c <= 0.04045f ? c / 12.92f : std::pow((c + 0.055f) / 1.055f, 2.4f);
}

glm::vec3 srgb_to_linear(glm::vec3 c) {
    return {srgb_to_linear(c.x), srgb_to_linear(c.y), srgb_to_linear(c.z)};
}

float linear_to_srgb(float c) {
    c = std::clamp(c, 0.0f, 1.0f);
    return c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1.0f / 2.4f) - 0.055f;
}

float smoothstep(float edge0, float edge1, float x) {
    const float t = std::clamp((x - edge0) / (edge1 - edge0), 0.0f, 1.0f);
    return t * t * (3.0f - 2.0f * t);
}

std::uint32_t hash32(std::uint32_t x) {
    x ^= x >> 16;
    x *= 0x7feb352dU;
    x ^= x >> 15;
    x *= 0x846ca68bU;
    x ^= x >> 16;
    return x;
}

float hash_unit(std::uint32_t x) {
    return static_cast<float>(hash32(x) >> 8) * (1.0f / 16777216.0f);
}

// ---------------------------------------------------------------------------------------------
// Camera geometry

// The camera as an orthonormal frame and a focal length in the units of a target of
// width × height (pixels or samples). View coordinates: x right, y up, z = depth along forward.
struct ViewFrame {
    glm::vec3 eye{0.0f};
    glm::vec3 right{1, 0, 0};
    glm::vec3 up{0, 1, 0};
    glm::vec3 forward{0, 0, -1};
    float focal = 1.0f;  // target units per unit of x/z
    float centre_x = 0.0f;
    float centre_y = 0.0f;
    float tan_half_width = 1.0f;
    float tan_half_height = 1.0f;
    float near_distance = 0.01f;

    glm::vec3 to_view(glm::vec3 p) const {
        const glm::vec3 d = p - eye;
        return {glm::dot(d, right), glm::dot(d, up), glm::dot(d, forward)};
    }
    // Precondition: v.z > 0.
    glm::vec2 to_screen(glm::vec3 v) const {
        return {centre_x + focal * v.x / v.z, centre_y - focal * v.y / v.z};
    }
    // Direction through a target point, scaled so that its forward component is 1: a point at
    // view depth z along it is eye + z·ray.
    glm::vec3 ray(float sx, float sy) const {
        return forward + right * ((sx - centre_x) / focal) + up * ((centre_y - sy) / focal);
    }
};

Result<ViewFrame> make_view_frame(const Camera& camera, float width, float height) {
    if (!is_finite(camera.eye) || !is_finite(camera.target) || !is_finite(camera.up))
        return Error{"camera: eye, target and up must be finite"};
    const glm::vec3 view = camera.target - camera.eye;
    const float distance = glm::length(view);
    if (!(distance > 0.0f)) return Error{"camera: eye and target are the same point"};
    if (!(camera.vertical_fov_degrees > 0.0f && camera.vertical_fov_degrees < 179.0f))
        return Error{"camera: vertical field of view " +
                     std::to_string(camera.vertical_fov_degrees) + " degrees is outside (0, 179)"};
    if (!(camera.near_distance > 0.0f) || !std::isfinite(camera.near_distance))
        return Error{"camera: near distance must be positive"};
    ViewFrame frame;
    frame.eye = camera.eye;
    frame.forward = view / distance;
    const glm::vec3 side = glm::cross(frame.forward, camera.up);
    const float side_length = glm::length(side);
    if (!(side_length > 1e-6f * std::max(1.0f, glm::length(camera.up))))
        return Error{"camera: up is parallel to the view direction"};
    frame.right = side / side_length;
    frame.up = glm::cross(frame.right, frame.forward);
    const float half_fov = 0.5f * camera.vertical_fov_degrees * std::numbers::pi_v<float> / 180.0f;
    frame.tan_half_height = std::tan(half_fov);
    frame.tan_half_width = frame.tan_half_height * width / height;
    frame.focal = 0.5f * height / frame.tan_half_height;
    frame.centre_x = 0.5f * width;
    frame.centre_y = 0.5f * height;
    frame.near_distance = camera.near_distance;
    return frame;
}

// ---------------------------------------------------------------------------------------------
// Rasteriser: fixed-point triangles, binned into tiles, drawn into a depth-key + triangle-id
// buffer. Triangles are set up where they are drawn, from vertices projected once: no array
// of set-up triangles (page faults on fresh memory are what costs most here).

// A vertex projected into the target: sample coordinates in 1/256 and its depth key.
struct FixedVertex {
    std::int32_t x = 0;
    std::int32_t y = 0;
    float key = 0.0f;
};

// Whether a vertex's FixedVertex can be used as it is.
enum VertexState : std::uint8_t { projected = 0, needs_clipping = 1, not_finite = 2 };

std::int32_t to_fixed(float sample_coordinate) {
    return static_cast<std::int32_t>(std::lrint(sample_coordinate * subpixel_scale));
}

struct RasterTriangle {
    std::array<FixedVertex, 3> v;  // positive signed area in y-down screen terms
    float key_dx = 0.0f;           // depth-key change per sample in x
    float key_dy = 0.0f;           // and in y
    std::int32_t min_x = 0, min_y = 0, max_x = -1, max_y = -1;  // covered samples, inclusive
    std::uint32_t triangle = 0;                                 // index of the mesh triangle
};

// The samples one screen triangle may cover, its corners in rasteriser order; false when it
// covers no sample centre, is degenerate, or is a culled back face. Front faces are
// counter-clockwise in the world, which after the y-down projection means negative signed area.
bool cover_triangle(std::array<FixedVertex, 3> v, std::uint32_t triangle, bool cull_back_faces,
                    int target_width, int target_height, RasterTriangle& t) {
    const std::int64_t area = (static_cast<std::int64_t>(v[1].x) - v[0].x) * (v[2].y - v[0].y) -
                              (static_cast<std::int64_t>(v[2].x) - v[0].x) * (v[1].y - v[0].y);
    if (area == 0) return false;
    if (area < 0)
        std::swap(v[1], v[2]);
    else if (cull_back_faces)
        return false;
    // Sample i's centre is at i·256 + 128: the first and last centres inside [lo, hi]
    // (an arithmetic shift rounds toward −∞).
    auto first_sample = [](std::int64_t lo) { return (lo - half_sample + 255) >> 8; };
    auto last_sample = [](std::int64_t hi) { return (hi - half_sample) >> 8; };
    const std::int64_t min_x =
        std::max<std::int64_t>(first_sample(std::min({v[0].x, v[1].x, v[2].x})), 0);
    const std::int64_t max_x =
        std::min<std::int64_t>(last_sample(std::max({v[0].x, v[1].x, v[2].x})), target_width - 1);
    const std::int64_t min_y =
        std::max<std::int64_t>(first_sample(std::min({v[0].y, v[1].y, v[2].y})), 0);
    const std::int64_t max_y =
        std::min<std::int64_t>(last_sample(std::max({v[0].y, v[1].y, v[2].y})), target_height - 1);
    if (min_x > max_x || min_y > max_y) return false;
    t.v = v;
    t.min_x = static_cast<std::int32_t>(min_x);
    t.max_x = static_cast<std::int32_t>(max_x);
    t.min_y = static_cast<std::int32_t>(min_y);
    t.max_y = static_cast<std::int32_t>(max_y);
    t.triangle = triangle;
    return true;
}

// The depth-key plane through a covered triangle's snapped corners.
void add_depth_plane(RasterTriangle& t) {
    const std::array<FixedVertex, 3>& v = t.v;
    const float dx1 = static_cast<float>(v[1].x - v[0].x) / subpixel_scale;
    const float dy1 = static_cast<float>(v[1].y - v[0].y) / subpixel_scale;
    const float dx2 = static_cast<float>(v[2].x - v[0].x) / subpixel_scale;
    const float dy2 = static_cast<float>(v[2].y - v[0].y) / subpixel_scale;
    const float inverse_area = 1.0f / (dx1 * dy2 - dx2 * dy1);
    const float dk1 = v[1].key - v[0].key;
    const float dk2 = v[2].key - v[0].key;
    t.key_dx = (dk1 * dy2 - dk2 * dy1) * inverse_area;
    t.key_dy = (dk2 * dx1 - dk1 * dx2) * inverse_area;
}

// cover_triangle and add_depth_plane: a triangle ready to rasterise.
bool setup_triangle(const std::array<FixedVertex, 3>& v, std::uint32_t triangle,
                    bool cull_back_faces, int target_width, int target_height, RasterTriangle& t) {
    if (!cover_triangle(v, triangle, cull_back_faces, target_width, target_height, t)) return false;
    add_depth_plane(t);
    return true;
}

// The mesh's triangles as the binning and raster passes see them.
struct TriangleSource {
    const Mesh* mesh = nullptr;
    std::vector<FixedVertex> vertices;  // #V
    std::vector<std::uint8_t> states;   // #V, VertexState
    bool cull_bark_back_faces = false;  // the camera culls, the sun's shadow map does not
    bool show_leaves = true;
    int width = 0, height = 0;            // target, samples
    std::vector<RasterTriangle> clipped;  // pieces of the triangles that needed clipping

    bool leaf(std::uint32_t vertex) const {
        return !mesh->materials.empty() && mesh->materials[vertex] == Material::leaf;
    }
    // The samples triangle t covers when drawn straight from its vertices; false when it draws
    // nothing that way (hidden leaf, not finite, culled, between samples, or its pieces are in
    // `clipped`).
    bool cover(std::uint32_t t, RasterTriangle& out) const {
        const std::uint32_t a = mesh->indices[3 * t], b = mesh->indices[3 * t + 1],
                            c = mesh->indices[3 * t + 2];
        if ((states[a] | states[b] | states[c]) != projected) return false;
        const bool is_leaf = leaf(a);
        if (is_leaf && !show_leaves) return false;
        return cover_triangle({vertices[a], vertices[b], vertices[c]}, t,
                              cull_bark_back_faces && !is_leaf, width, height, out);
    }
    // cover() with the depth plane: ready to rasterise.
    bool setup(std::uint32_t t, RasterTriangle& out) const {
        if (!cover(t, out)) return false;
        add_depth_plane(out);
        return true;
    }
};

// Bin entries with this bit set index TriangleSource::clipped, others are mesh triangles.
constexpr std::uint32_t clipped_flag = 0x80000000u;

// Entries per tile, in a fixed order (mesh triangles in index order, then clipped pieces):
// a CSR list.
struct TileBins {
    int tiles_x = 0;
    int tiles_y = 0;
    int tile_size = 0;  // samples
    std::vector<std::uint32_t> offsets;
    std::vector<std::uint32_t> items;

    std::span<const std::uint32_t> of(int tile) const {
        return {items.data() + offsets[tile], offsets[tile + 1] - offsets[tile]};
    }
};

TileBins empty_bins(int tile_size, int target_width, int target_height) {
    TileBins bins;
    bins.tile_size = tile_size;
    bins.tiles_x = (target_width + tile_size - 1) / tile_size;
    bins.tiles_y = (target_height + tile_size - 1) / tile_size;
    return bins;
}

// Tiles a triangle touches, inclusive; x0 > x1 when none.
struct TileRect {
    std::uint16_t x0 = 1, y0 = 0, x1 = 0, y1 = 0;
};

TileRect tile_rect(const RasterTriangle& t, int tile_size) {
    return {static_cast<std::uint16_t>(t.min_x / tile_size),
            static_cast<std::uint16_t>(t.min_y / tile_size),
            static_cast<std::uint16_t>(t.max_x / tile_size),
            static_cast<std::uint16_t>(t.max_y / tile_size)};
}

// A counting sort of triangles into tiles, in parallel over fixed chunks of triangles; the
// entries of a tile come out in triangle order whatever the thread count.
TileBins bin_triangles(const TriangleSource& source, int tile_size, int threads) {
    TileBins bins = empty_bins(tile_size, source.width, source.height);
    const auto tiles_x = static_cast<std::size_t>(bins.tiles_x);
    const std::size_t tile_count = tiles_x * static_cast<std::size_t>(bins.tiles_y);
    const std::size_t triangle_count = source.mesh->triangle_count();
    constexpr std::size_t chunk = 16384;
    const std::size_t chunks = (triangle_count + chunk - 1) / chunk;
    // Row c: how many entries chunk c puts in each tile, then where it starts writing them.
    // The last row is for the clipped pieces.
    std::vector<std::uint32_t> cursor((chunks + 1) * tile_count, 0);
    std::vector<TileRect> rects(triangle_count);
    auto for_each_tile = [&](TileRect r, auto&& visit) {
        for (std::size_t ty = r.y0; ty <= r.y1; ++ty)
            for (std::size_t tx = r.x0; tx <= r.x1; ++tx)
                visit(ty * tiles_x + tx);
    };
    const auto signed_chunks = static_cast<std::int64_t>(chunks);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
    for (std::int64_t c = 0; c < signed_chunks; ++c) {
        std::uint32_t* counts = &cursor[static_cast<std::size_t>(c) * tile_count];
        const std::size_t first = static_cast<std::size_t>(c) * chunk;
        for (std::size_t t = first; t < std::min(triangle_count, first + chunk); ++t) {
            RasterTriangle r;
            if (!source.cover(static_cast<std::uint32_t>(t), r)) continue;
            rects[t] = tile_rect(r, tile_size);
            for_each_tile(rects[t], [&](std::size_t tile) { ++counts[tile]; });
        }
    }
    std::uint32_t* clipped_counts = &cursor[chunks * tile_count];
    for (const RasterTriangle& r : source.clipped)
        for_each_tile(tile_rect(r, tile_size), [&](std::size_t tile) { ++clipped_counts[tile]; });

    bins.offsets.assign(tile_count + 1, 0);
    std::uint32_t running = 0;
    for (std::size_t tile = 0; tile < tile_count; ++tile) {
        bins.offsets[tile] = running;
        for (std::size_t c = 0; c <= chunks; ++c) {
            const std::uint32_t count = cursor[c * tile_count + tile];
            cursor[c * tile_count + tile] = running;
            running += count;
        }
    }
    bins.offsets[tile_count] = running;
    bins.items.resize(running);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
    for (std::int64_t c = 0; c < signed_chunks; ++c) {
        std::uint32_t* next = &cursor[static_cast<std::size_t>(c) * tile_count];
        const std::size_t first = static_cast<std::size_t>(c) * chunk;
        for (std::size_t t = first; t < std::min(triangle_count, first + chunk); ++t)
            for_each_tile(rects[t], [&](std::size_t tile) {
                bins.items[next[tile]++] = static_cast<std::uint32_t>(t);
            });
    }
    for (std::size_t i = 0; i < source.clipped.size(); ++i)
        for_each_tile(tile_rect(source.clipped[i], tile_size), [&](std::size_t tile) {
            bins.items[clipped_counts[tile]++] = clipped_flag | static_cast<std::uint32_t>(i);
        });
    return bins;
}

// A window of a depth/id buffer: the tile's samples [x0, x1) × [y0, y1) in target coordinates,
// stored from `keys` with `stride` per row. `ids` may be null (the shadow map keeps depth only).
struct RasterWindow {
    int x0, y0, x1, y1;
    float* keys;
    std::uint32_t* ids;
    std::size_t stride;
};

void rasterise_triangle(const RasterTriangle& t, const RasterWindow& window) {
    const int x_begin = std::max(t.min_x, window.x0);
    const int x_end = std::min(t.max_x, window.x1 - 1);
    const int y_begin = std::max(t.min_y, window.y0);
    const int y_end = std::min(t.max_y, window.y1 - 1);
    if (x_begin > x_end || y_begin > y_end) return;
    const std::int64_t px = static_cast<std::int64_t>(x_begin) * 256 + half_sample;
    const std::int64_t py = static_cast<std::int64_t>(y_begin) * 256 + half_sample;
    std::array<std::int64_t, 3> edge_row, step_x, step_y;
    for (int k = 0; k < 3; ++k) {
        const FixedVertex& a = t.v[k];
        const FixedVertex& b = t.v[(k + 1) % 3];
        const std::int64_t dx = static_cast<std::int64_t>(b.x) - a.x;
        const std::int64_t dy = static_cast<std::int64_t>(b.y) - a.y;
        // Top-left rule: a sample exactly on an edge belongs to the triangle on whose top or
        // left side it lies, so shared edges are drawn once.
        const bool top_left = dy < 0 || (dy == 0 && dx > 0);
        edge_row[k] = dx * (py - a.y) - dy * (px - a.x) - (top_left ? 0 : 1);
        step_x[k] = -dy * 256;
        step_y[k] = dx * 256;
    }
    const float origin_x = static_cast<float>(t.v[0].x) / subpixel_scale;
    const float origin_y = static_cast<float>(t.v[0].y) / subpixel_scale;
    for (int y = y_begin; y <= y_end; ++y) {
        std::int64_t e0 = edge_row[0], e1 = edge_row[1], e2 = edge_row[2];
        const float key_row = t.v[0].key +
                              t.key_dx * (static_cast<float>(x_begin) + 0.5f - origin_x) +
                              t.key_dy * (static_cast<float>(y) + 0.5f - origin_y);
        const std::size_t row = static_cast<std::size_t>(y - window.y0) * window.stride;
        for (int x = x_begin; x <= x_end; ++x) {
            if ((e0 | e1 | e2) >= 0) {
                const float key = key_row + t.key_dx * static_cast<float>(x - x_begin);
                const std::size_t at = row + static_cast<std::size_t>(x - window.x0);
                if (key > window.keys[at]) {
                    window.keys[at] = key;
                    if (window.ids) window.ids[at] = t.triangle;
                }
            }
            e0 += step_x[0];
            e1 += step_x[1];
            e2 += step_x[2];
        }
        edge_row[0] += step_y[0];
        edge_row[1] += step_y[1];
        edge_row[2] += step_y[2];
    }
}

// Nearest surface per sample, ties to the earlier entry in `bin`.
void rasterise_tile(const TriangleSource& source, std::span<const std::uint32_t> bin,
                    const RasterWindow& window) {
    for (const std::uint32_t entry : bin) {
        if (entry & clipped_flag) {
            rasterise_triangle(source.clipped[entry & ~clipped_flag], window);
            continue;
        }
        RasterTriangle t;
        if (source.setup(entry, t)) rasterise_triangle(t, window);
    }
}

int thread_count_for(const RenderOptions& options) {
    return options.thread_count > 0 ? options.thread_count : omp_get_max_threads();
}
// ---------------------------------------------------------------------------------------------
// The scene as the shader sees it.

struct ShadowMap {
    int size = 0;  // 0: no shadows
    glm::vec3 origin{0.0f};
    glm::vec3 right{1, 0, 0}, up{0, 1, 0}, forward{0, -1, 0};  // forward: the sun's rays
    float texel = 1.0f;                                        // world size of one texel
    std::unique_ptr<float[]> keys;  // size², −distance along forward; filled per tile

    // Fraction of sunlight reaching p, with a box filter of (2·radius + 1) texels and bilinear
    // edges. Callers push p off its surface toward the sun against self-shadowing.
    float visibility(glm::vec3 p, int radius) const {
        if (size == 0) return 1.0f;
        const glm::vec3 d = p - origin;
        const float half = 0.5f * static_cast<float>(size);
        const float u = glm::dot(d, right) / texel + half - 0.5f;
        const float v = half - glm::dot(d, up) / texel - 0.5f;
        const float key = -glm::dot(d, forward) + 0.5f * texel;
        // Off the map (or not finite): nothing there to cast a shadow.
        const float reach = static_cast<float>(radius + 2);
        if (!(u > -reach && v > -reach && u < static_cast<float>(size) + reach &&
              v < static_cast<float>(size) + reach))
            return 1.0f;
        const int base_x = static_cast<int>(std::floor(u)) - radius;
        const int base_y = static_cast<int>(std::floor(v)) - radius;
        const float fx = u - std::floor(u);
        const float fy = v - std::floor(v);
        const int taps = 2 * radius + 2;
        float lit = 0.0f;
        for (int j = 0; j < taps; ++j) {
            const int y = base_y + j;
            const float wy = j == 0 ? 1.0f - fy : (j == taps - 1 ? fy : 1.0f);
            for (int i = 0; i < taps; ++i) {
                const int x = base_x + i;
                const float wx = i == 0 ? 1.0f - fx : (i == taps - 1 ? fx : 1.0f);
                bool sample_lit = true;
                if (x >= 0 && y >= 0 && x < size && y < size)
                    sample_lit = key >= keys[static_cast<std::size_t>(y) * size + x];
                if (sample_lit) lit += wx * wy;
            }
        }
        const float total = static_cast<float>((2 * radius + 1) * (2 * radius + 1));
        return lit / total;
    }
};

struct Lighting {
    glm::vec3 to_sun{0, 1, 0};
    glm::vec3 sun{0.0f};
    glm::vec3 sky_ambient{0.0f};
    glm::vec3 ground_bounce{0.0f};
    glm::vec3 sky_top{0.0f};
    glm::vec3 sky_horizon{0.0f};
    glm::vec3 ground_albedo{0.0f};
    glm::vec3 bark_albedo{0.0f};
    glm::vec3 leaf_albedo{0.0f};
    glm::vec3 fill{0.0f};  // from the camera
};

// Where the crown is, roughly: an ellipsoid whose inside gets less sky light (a cheap ambient
// occlusion that makes the crown read as a volume) and whose footprint darkens the ground.
struct Crown {
    glm::vec3 centre{0.0f};
    glm::vec3 inverse_radii{1.0f};
    float scene_size = 1.0f;

    float sky_access(glm::vec3 p) const {
        const glm::vec3 q = (p - centre) * inverse_radii;
        return 0.45f + 0.55f * smoothstep(0.0f, 1.05f, glm::length(q));
    }
    float ground_sky_access(glm::vec3 p) const {
        const float qx = (p.x - centre.x) * inverse_radii.x;
        const float qz = (p.z - centre.z) * inverse_radii.z;
        return 1.0f - 0.5f * std::exp(-1.6f * (qx * qx + qz * qz));
    }
};

struct Scene {
    const Mesh* mesh = nullptr;
    std::vector<glm::vec3> derived_normals;  // used when mesh normals are missing or stale
    const std::vector<glm::vec3>* normals = nullptr;
    Lighting light;
    ShadowMap shadow;
    Crown crown;
    bool ground = true;
    float ground_y = 0.0f;
};

glm::vec3 sky_colour(const Scene& scene, glm::vec3 direction) {
    const float elevation = direction.y / glm::length(direction);
    const float t = std::sqrt(std::max(elevation, 0.0f));
    return glm::mix(scene.light.sky_horizon, scene.light.sky_top, t);
}

glm::vec3 hemisphere_light(const Lighting& light, glm::vec3 normal) {
    return glm::mix(light.ground_bounce, light.sky_ambient, 0.5f + 0.5f * normal.y);
}

glm::vec3 leaf_tint(std::uint32_t branch) {
    // Each branch's leaves get their own shade: the crown reads as clusters, not a green blob.
    const float brightness = 0.82f + 0.36f * hash_unit(branch * 2u + 1u);
    const float yellowing = 0.3f * hash_unit(branch * 2u + 2u);
    return brightness * glm::mix(glm::vec3(1.0f), glm::vec3(1.35f, 1.1f, 0.45f), yellowing);
}

glm::vec3 shade_surface(const Scene& scene, std::uint32_t triangle, glm::vec3 eye, glm::vec3 ray) {
    const Mesh& mesh = *scene.mesh;
    const std::uint32_t i0 = mesh.indices[3 * triangle];
    const std::uint32_t i1 = mesh.indices[3 * triangle + 1];
    const std::uint32_t i2 = mesh.indices[3 * triangle + 2];
    const glm::vec3 p0 = mesh.positions[i0];
    const glm::vec3 e1 = mesh.positions[i1] - p0;
    const glm::vec3 e2 = mesh.positions[i2] - p0;
    // Barycentrics where the sample's ray meets the triangle's plane: exact perspective.
    float u = 1.0f / 3.0f, v = 1.0f / 3.0f;
    const glm::vec3 p_vector = glm::cross(ray, e2);
    const float det = glm::dot(e1, p_vector);
    if (std::abs(det) > 1e-30f) {
        const glm::vec3 t_vector = eye - p0;
        u = glm::dot(t_vector, p_vector) / det;
        v = glm::dot(ray, glm::cross(t_vector, e1)) / det;
        // Samples on an edge may land a rounding error outside.
        u = std::clamp(u, 0.0f, 1.0f);
        v = std::clamp(v, 0.0f, 1.0f);
        if (u + v > 1.0f) {
            const float s = 1.0f / (u + v);
            u *= s;
            v *= s;
        }
    }
    const glm::vec3 position = p0 + u * e1 + v * e2;
    glm::vec3 geometric = glm::cross(e1, e2);
    const float geometric_length = glm::length(geometric);
    geometric = geometric_length > 0.0f ? geometric / geometric_length : -ray / glm::length(ray);
    const std::vector<glm::vec3>& normals = *scene.normals;
    glm::vec3 normal = normals[i0] * (1.0f - u - v) + normals[i1] * u + normals[i2] * v;
    const float normal_length = glm::length(normal);
    normal = normal_length > 1e-12f ? normal / normal_length : geometric;
    // Shade the side the camera sees (leaves are two-sided).
    if (glm::dot(geometric, ray) > 0.0f) {
        geometric = -geometric;
        normal = -normal;
    }
    if (glm::dot(normal, geometric) < 0.0f) normal = geometric;

    const bool leaf = !mesh.materials.empty() && mesh.materials[i0] == Material::leaf;
    glm::vec3 albedo = scene.light.bark_albedo;
    if (leaf) {
        const std::uint32_t branch =
            mesh.branch_ids.size() == mesh.positions.size() ? mesh.branch_ids[i0] : 0u;
        albedo = glm::min(scene.light.leaf_albedo * leaf_tint(branch), glm::vec3(1.0f));
    }
    const glm::vec3 to_sun = scene.light.to_sun;
    const float sun_side = glm::dot(geometric, to_sun);
    const glm::vec3 lit_side = sun_side >= 0.0f ? geometric : -geometric;
    const float texel = scene.shadow.texel;
    const float visibility =
        scene.shadow.visibility(position + lit_side * (1.5f * texel) + to_sun * texel, 1);
    float direct = std::max(glm::dot(normal, to_sun), 0.0f);
    // Light through a leaf lit from behind.
    if (leaf) direct += 0.35f * std::max(-sun_side, 0.0f);
    const glm::vec3 ambient =
        hemisphere_light(scene.light, normal) * scene.crown.sky_access(position);
    // A weak light from the camera keeps back-lit views readable and rounds the branches off
    // toward their silhouettes.
    const float facing = std::max(-glm::dot(normal, ray) / glm::length(ray), 0.0f);
    return albedo * (scene.light.sun * (direct * visibility) + ambient + scene.light.fill * facing);
}

glm::vec3 shade_ground(const Scene& scene, glm::vec3 position) {
    const float visibility =
        scene.shadow.visibility(position + glm::vec3(0.0f, scene.shadow.texel, 0.0f), 1);
    const float sun = std::max(scene.light.to_sun.y, 0.0f);
    const glm::vec3 ambient = scene.light.sky_ambient * scene.crown.ground_sky_access(position);
    const glm::vec3 lit =
        scene.light.ground_albedo * (scene.light.sun * (sun * visibility) + ambient);
    // The ground fades into the horizon's haze, so that it meets the sky without a seam.
    const float distance = glm::length(
        glm::vec2(position.x - scene.crown.centre.x, position.z - scene.crown.centre.z));
    const float size = scene.crown.scene_size;
    const float haze = 1.0f - std::exp(-std::max(distance - 1.5f * size, 0.0f) / (10.0f * size));
    return glm::mix(lit, scene.light.sky_horizon, haze);
}

// ---------------------------------------------------------------------------------------------
// Overlays

struct OverlayStroke {
    glm::vec2 a{0.0f}, b{0.0f};  // sample coordinates
    float key_a = 0.0f, key_b = 0.0f;
    float half_width = 1.0f;  // samples; for a marker, its radius
    float outline = 0.0f;     // markers: width of the dark rim, samples
    glm::vec3 colour{0.0f};   // linear
    float occluded_opacity = 1.0f;
    std::int32_t min_x = 0, min_y = 0, max_x = -1, max_y = -1;
};

// Clips a screen segment to the rectangle [lo, hi] (Liang–Barsky); keys follow linearly, as
// 1/depth does along a projected line.
bool clip_segment(OverlayStroke& s, glm::vec2 lo, glm::vec2 hi) {
    float t0 = 0.0f, t1 = 1.0f;
    const glm::vec2 d = s.b - s.a;
    auto clip = [&](float p, float q) {
        if (p == 0.0f) return q >= 0.0f;
        const float r = q / p;
        if (p < 0.0f) {
            if (r > t1) return false;
            t0 = std::max(t0, r);
        } else {
            if (r < t0) return false;
            t1 = std::min(t1, r);
        }
        return true;
    };
    if (!clip(-d.x, s.a.x - lo.x) || !clip(d.x, hi.x - s.a.x) || !clip(-d.y, s.a.y - lo.y) ||
        !clip(d.y, hi.y - s.a.y))
        return false;
    const glm::vec2 a = s.a + t0 * d, b = s.a + t1 * d;
    const float ka = s.key_a + t0 * (s.key_b - s.key_a), kb = s.key_a + t1 * (s.key_b - s.key_a);
    s.a = a;
    s.b = b;
    s.key_a = ka;
    s.key_b = kb;
    return true;
}

void set_stroke_bounds(OverlayStroke& s, int target_width, int target_height) {
    const float reach = s.half_width + 1.0f;
    s.min_x = std::max(0, static_cast<int>(std::floor(std::min(s.a.x, s.b.x) - reach)));
    s.min_y = std::max(0, static_cast<int>(std::floor(std::min(s.a.y, s.b.y) - reach)));
    s.max_x =
        std::min(target_width - 1, static_cast<int>(std::ceil(std::max(s.a.x, s.b.x) + reach)));
    s.max_y =
        std::min(target_height - 1, static_cast<int>(std::ceil(std::max(s.a.y, s.b.y) + reach)));
}

std::vector<OverlayStroke> overlay_strokes(const RenderOptions& options, const ViewFrame& view,
                                           int target_width, int target_height) {
    std::vector<OverlayStroke> strokes;
    const auto samples = static_cast<float>(options.supersampling);
    const glm::vec2 lo(-8.0f * samples), hi(static_cast<float>(target_width) + 8.0f * samples,
                                            static_cast<float>(target_height) + 8.0f * samples);
    for (const LineSet& set : options.line_sets) {
        const glm::vec3 colour = srgb_to_linear(set.colour);
        for (std::size_t s = 0; s + 1 < set.segments.size(); s += 2) {
            const glm::vec3 pa = set.positions[set.segments[s]];
            const glm::vec3 pb = set.positions[set.segments[s + 1]];
            if (!is_finite(pa) || !is_finite(pb)) continue;
            glm::vec3 va = view.to_view(pa), vb = view.to_view(pb);
            const float near = view.near_distance;
            if (va.z < near && vb.z < near) continue;
            if (va.z < near) va = glm::mix(va, vb, (near - va.z) / (vb.z - va.z));
            if (vb.z < near) vb = glm::mix(vb, va, (near - vb.z) / (va.z - vb.z));
            OverlayStroke stroke;
            stroke.a = view.to_screen(va);
            stroke.b = view.to_screen(vb);
            stroke.key_a = 1.0f / va.z;
            stroke.key_b = 1.0f / vb.z;
            stroke.half_width = 0.5f * set.width_pixels * samples;
            stroke.colour = colour;
            stroke.occluded_opacity = set.occluded_opacity;
            if (!clip_segment(stroke, lo, hi)) continue;
            set_stroke_bounds(stroke, target_width, target_height);
            if (stroke.min_x <= stroke.max_x && stroke.min_y <= stroke.max_y)
                strokes.push_back(stroke);
        }
    }
    const glm::vec3 marker_colour = srgb_to_linear(options.marker_colour);
    for (const glm::vec3& marker : options.markers) {
        if (!is_finite(marker)) continue;
        const glm::vec3 v = view.to_view(marker);
        if (!(v.z >= view.near_distance)) continue;
        OverlayStroke stroke;
        stroke.a = stroke.b = view.to_screen(v);
        if (!(stroke.a.x > lo.x && stroke.a.x < hi.x && stroke.a.y > lo.y && stroke.a.y < hi.y))
            continue;
        stroke.key_a = stroke.key_b = 1.0f / v.z;
        stroke.half_width = options.marker_radius_pixels * samples;
        stroke.outline = std::min(samples, 0.5f * stroke.half_width);
        stroke.colour = marker_colour;
        stroke.occluded_opacity = options.markers_occluded_opacity;
        set_stroke_bounds(stroke, target_width, target_height);
        if (stroke.min_x <= stroke.max_x && stroke.min_y <= stroke.max_y) strokes.push_back(stroke);
    }
    return strokes;
}

void draw_stroke(const OverlayStroke& s, const RasterWindow& window, glm::vec3* colours) {
    const int x_begin = std::max(s.min_x, window.x0), x_end = std::min(s.max_x, window.x1 - 1);
    const int y_begin = std::max(s.min_y, window.y0), y_end = std::min(s.max_y, window.y1 - 1);
    const glm::vec2 d = s.b - s.a;
    const float length_squared = glm::dot(d, d);
    const glm::vec3 rim = s.colour * 0.25f;
    for (int y = y_begin; y <= y_end; ++y)
        for (int x = x_begin; x <= x_end; ++x) {
            const glm::vec2 p(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f);
            const float t = length_squared > 0.0f
                                ? std::clamp(glm::dot(p - s.a, d) / length_squared, 0.0f, 1.0f)
                                : 0.0f;
            const float distance = glm::length(p - (s.a + t * d));
            const float coverage = std::clamp(s.half_width + 0.5f - distance, 0.0f, 1.0f);
            if (coverage <= 0.0f) continue;
            const std::size_t at = static_cast<std::size_t>(y - window.y0) * window.stride +
                                   static_cast<std::size_t>(x - window.x0);
            const float key = s.key_a + t * (s.key_b - s.key_a);
            // Something nearer than the line at this sample hides it.
            const bool occluded = window.keys[at] > key * (1.0f + 1e-4f);
            const float opacity = coverage * (occluded ? s.occluded_opacity : 1.0f);
            if (opacity <= 0.0f) continue;
            glm::vec3 colour = s.colour;
            if (s.outline > 0.0f) {
                const float inner =
                    std::clamp(s.half_width - s.outline + 0.5f - distance, 0.0f, 1.0f);
                colour = glm::mix(rim, s.colour, inner);
            }
            colours[at] = glm::mix(colours[at], colour, opacity);
        }
}

// Strokes per tile, in stroke order (few strokes: serial).
TileBins bin_strokes(const std::vector<OverlayStroke>& strokes, int tile_size, int target_width,
                     int target_height) {
    TileBins bins = empty_bins(tile_size, target_width, target_height);
    const auto tiles_x = static_cast<std::size_t>(bins.tiles_x);
    const std::size_t tile_count = tiles_x * static_cast<std::size_t>(bins.tiles_y);
    std::vector<std::vector<std::uint32_t>> lists(tile_count);
    for (std::size_t i = 0; i < strokes.size(); ++i) {
        const OverlayStroke& s = strokes[i];
        for (int ty = s.min_y / tile_size; ty <= s.max_y / tile_size; ++ty)
            for (int tx = s.min_x / tile_size; tx <= s.max_x / tile_size; ++tx)
                lists[static_cast<std::size_t>(ty) * tiles_x + static_cast<std::size_t>(tx)]
                    .push_back(static_cast<std::uint32_t>(i));
    }
    bins.offsets.assign(tile_count + 1, 0);
    for (std::size_t tile = 0; tile < tile_count; ++tile) {
        bins.offsets[tile + 1] =
            bins.offsets[tile] + static_cast<std::uint32_t>(lists[tile].size());
        bins.items.insert(bins.items.end(), lists[tile].begin(), lists[tile].end());
    }
    return bins;
}

// ---------------------------------------------------------------------------------------------
// Passes

// Checks what would make the renderer read out of bounds or divide by zero.
Status check_inputs(const Mesh& mesh, const RenderOptions& options) {
    const std::string where = "render_tree: ";
    if (options.width < 1 || options.height < 1 || options.width > max_image_side ||
        options.height > max_image_side)
        return Error{where + "image size " + std::to_string(options.width) + "x" +
                     std::to_string(options.height) + " is outside 1.." +
                     std::to_string(max_image_side)};
    if (options.supersampling < 1 || options.supersampling > 4)
        return Error{where + "supersampling " + std::to_string(options.supersampling) +
                     " is outside 1..4"};
    if (options.thread_count < 0)
        return Error{where + "thread count " + std::to_string(options.thread_count) +
                     " is negative"};
    if (options.shadows && options.shadow_map_size != 0 &&
        (options.shadow_map_size < 64 || options.shadow_map_size > 8192))
        return Error{where + "shadow map size " + std::to_string(options.shadow_map_size) +
                     " is neither 0 (automatic) nor within 64..8192"};
    if (!is_finite(options.light_direction) || glm::length(options.light_direction) <= 0.0f)
        return Error{where + "light direction must be finite and non-zero"};
    if (options.ground_height && !std::isfinite(*options.ground_height))
        return Error{where + "ground height must be finite"};
    if (mesh.indices.size() % 3 != 0)
        return Error{where + "mesh has " + std::to_string(mesh.indices.size()) +
                     " indices, not a multiple of 3"};
    if (mesh.triangle_count() >= clipped_flag)
        return Error{where + "mesh has " + std::to_string(mesh.triangle_count()) +
                     " triangles, more than 2^31 - 1"};
    const std::size_t vertex_count = mesh.positions.size();
    for (std::size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= vertex_count)
            return Error{where + "triangle " + std::to_string(i / 3) + ": index " +
                         std::to_string(mesh.indices[i]) + " out of range (" +
                         std::to_string(vertex_count) + " vertices)"};
    if (!mesh.materials.empty() && mesh.materials.size() != vertex_count)
        return Error{where + "mesh has " + std::to_string(mesh.materials.size()) +
                     " materials for " + std::to_string(vertex_count) + " vertices"};
    // Widths are bounded because each stroke costs its width squared per unit of length.
    auto bad_size = [](float pixels) { return !(pixels > 0.0f && pixels <= 256.0f); };
    auto bad_opacity = [](float opacity) { return !(opacity >= 0.0f && opacity <= 1.0f); };
    if (bad_size(options.marker_radius_pixels) || bad_opacity(options.markers_occluded_opacity))
        return Error{where + "marker radius " + std::to_string(options.marker_radius_pixels) +
                     " or occluded opacity " + std::to_string(options.markers_occluded_opacity) +
                     " is outside (0, 256] or [0, 1]"};
    for (std::size_t s = 0; s < options.line_sets.size(); ++s) {
        const LineSet& set = options.line_sets[s];
        if (bad_size(set.width_pixels) || bad_opacity(set.occluded_opacity))
            return Error{where + "line set " + std::to_string(s) + ": width " +
                         std::to_string(set.width_pixels) + " or occluded opacity " +
                         std::to_string(set.occluded_opacity) + " is outside (0, 256] or [0, 1]"};
        if (set.segments.size() % 2 != 0)
            return Error{where + "line set " + std::to_string(s) + " has an odd number (" +
                         std::to_string(set.segments.size()) + ") of segment indices"};
        for (std::size_t i = 0; i < set.segments.size(); ++i)
            if (set.segments[i] >= set.positions.size())
                return Error{where + "line set " + std::to_string(s) + ": segment " +
                             std::to_string(i / 2) + ": index " + std::to_string(set.segments[i]) +
                             " out of range (" + std::to_string(set.positions.size()) +
                             " positions)"};
    }
    return ok_status();
}

std::vector<glm::vec3> smooth_normals(const Mesh& mesh) {
    std::vector<glm::vec3> normals(mesh.positions.size(), glm::vec3(0.0f));
    for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
        const std::uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1],
                            c = mesh.indices[3 * t + 2];
        const glm::vec3 n = glm::cross(mesh.positions[b] - mesh.positions[a],
                                       mesh.positions[c] - mesh.positions[a]);
        if (!is_finite(n)) continue;
        normals[a] += n;
        normals[b] += n;
        normals[c] += n;
    }
    for (glm::vec3& n : normals) {
        const float length = glm::length(n);
        n = length > 0.0f ? n / length : glm::vec3(0, 1, 0);
    }
    return normals;
}

bool vertex_drawn(const Mesh& mesh, std::size_t vertex, bool show_leaves) {
    return is_finite(mesh.positions[vertex]) &&
           (show_leaves || mesh.materials.empty() || mesh.materials[vertex] != Material::leaf);
}

// Bounds of the vertices that are drawn; nullopt when there are none.
std::optional<Bounds> drawn_bounds(const Mesh& mesh, bool show_leaves) {
    Bounds bounds{glm::vec3(std::numeric_limits<float>::max()),
                  glm::vec3(-std::numeric_limits<float>::max())};
    bool any = false;
    for (std::size_t v = 0; v < mesh.positions.size(); ++v)
        if (vertex_drawn(mesh, v, show_leaves)) {
            bounds.min = glm::min(bounds.min, mesh.positions[v]);
            bounds.max = glm::max(bounds.max, mesh.positions[v]);
            any = true;
        }
    if (!any) return std::nullopt;
    return bounds;
}

// The crown ellipsoid and the scene's size, from the drawn vertices.
Crown estimate_crown(const Mesh& mesh, bool show_leaves, const std::optional<Bounds>& drawn) {
    Crown crown;
    if (!drawn) return crown;
    crown.scene_size = std::max(glm::length(drawn->extent()), 1e-3f);
    // The crown: the leaves if any are drawn, else what is above the lower third (the bole).
    bool any_leaf = false;
    if (show_leaves)
        for (const Material material : mesh.materials)
            any_leaf = any_leaf || material == Material::leaf;
    const float bole_top = drawn->min.y + 0.33f * drawn->extent().y;
    // Mean and spread rather than extremes, so that one long branch does not inflate the crown
    // (and moving it changes the shading of the others little). A solid ellipsoid of radius r
    // has variance r²/5 along each axis.
    glm::dvec3 sum(0.0), sum_squares(0.0);
    std::size_t count = 0;
    for (std::size_t v = 0; v < mesh.positions.size(); ++v) {
        if (!vertex_drawn(mesh, v, show_leaves)) continue;
        const glm::vec3 p = mesh.positions[v];
        if (any_leaf ? mesh.materials[v] != Material::leaf : p.y < bole_top) continue;
        sum += glm::dvec3(p);
        sum_squares += glm::dvec3(p) * glm::dvec3(p);
        ++count;
    }
    if (count == 0) {
        crown.centre = 0.5f * (drawn->min + drawn->max);
        crown.inverse_radii = 2.0f / glm::max(drawn->extent(), glm::vec3(1e-3f));
        return crown;
    }
    const glm::dvec3 mean = sum / double(count);
    const glm::dvec3 variance =
        glm::max(sum_squares / double(count) - mean * mean, glm::dvec3(0.0));
    crown.centre = glm::vec3(mean);
    crown.inverse_radii =
        1.0f / glm::max(glm::vec3(glm::sqrt(5.0 * variance)), glm::vec3(0.02f * crown.scene_size));
    return crown;
}

// Renders the distance of the drawn triangles to the sun into `shadow`.
void render_shadow_map(const Mesh& mesh, const RenderOptions& options, const Bounds& drawn,
                       int threads, ShadowMap& shadow) {
    shadow.size = options.shadow_map_size;
    if (shadow.size == 0) {
        // About one texel per sample across the tree's picture: a power of two at least 1.5
        // times the picture's larger side.
        const int wanted = 3 * std::max(options.width, options.height) / 2;
        shadow.size = 512;
        while (shadow.size < wanted && shadow.size < 4096)
            shadow.size *= 2;
    }
    shadow.forward = -glm::normalize(options.light_direction);
    const glm::vec3 helper =
        std::abs(shadow.forward.y) < 0.99f ? glm::vec3(0, 1, 0) : glm::vec3(1, 0, 0);
    shadow.right = glm::normalize(glm::cross(shadow.forward, helper));
    shadow.up = glm::cross(shadow.right, shadow.forward);
    shadow.origin = 0.5f * (drawn.min + drawn.max);
    // The map covers the bounding sphere seen from the sun: everything that can cast a shadow.
    const float radius = std::max(0.5f * glm::length(drawn.extent()), 1e-4f) * 1.02f;
    shadow.texel = 2.0f * radius / static_cast<float>(shadow.size);
    const float half = 0.5f * static_cast<float>(shadow.size);

    TriangleSource source;
    source.mesh = &mesh;
    source.show_leaves = options.show_leaves;
    source.width = source.height = shadow.size;
    source.vertices.resize(mesh.positions.size());
    source.states.resize(mesh.positions.size());
    const auto vertex_count = static_cast<std::int64_t>(mesh.positions.size());
#pragma omp parallel for num_threads(threads) schedule(static)
    for (std::int64_t i = 0; i < vertex_count; ++i) {
        const auto v = static_cast<std::size_t>(i);
        const glm::vec3 d = mesh.positions[v] - shadow.origin;
        const float x = glm::dot(d, shadow.right) / shadow.texel + half;
        const float y = half - glm::dot(d, shadow.up) / shadow.texel;
        const float key = -glm::dot(d, shadow.forward);
        // Non-finite, or beyond the map by far (possible only for hidden leaves).
        const bool usable = std::abs(x - half) < 4.0f * half && std::abs(y - half) < 4.0f * half &&
                            std::isfinite(key);
        source.states[v] = usable ? projected : not_finite;
        if (usable) source.vertices[v] = {to_fixed(x), to_fixed(y), key};
    }
    const int tile_size = 64;
    const TileBins bins = bin_triangles(source, tile_size, threads);
    // Not value-initialised: each tile fills its own part, in parallel.
    shadow.keys.reset(new float[static_cast<std::size_t>(shadow.size) * shadow.size]);
    const int tile_count = bins.tiles_x * bins.tiles_y;
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
    for (int tile = 0; tile < tile_count; ++tile) {
        RasterWindow window;
        window.x0 = (tile % bins.tiles_x) * tile_size;
        window.y0 = (tile / bins.tiles_x) * tile_size;
        window.x1 = std::min(window.x0 + tile_size, shadow.size);
        window.y1 = std::min(window.y0 + tile_size, shadow.size);
        window.stride = static_cast<std::size_t>(shadow.size);
        window.keys = shadow.keys.get() + static_cast<std::size_t>(window.y0) * window.stride +
                      static_cast<std::size_t>(window.x0);
        window.ids = nullptr;
        for (int y = 0; y < window.y1 - window.y0; ++y)
            std::fill_n(window.keys + static_cast<std::size_t>(y) * window.stride,
                        window.x1 - window.x0, empty_key);
        rasterise_tile(source, bins.of(tile), window);
    }
}

// The mesh seen by the camera: vertices projected, and the triangles that reach behind the
// near plane or far outside the picture cut to the part that matters.
TriangleSource view_triangles(const Mesh& mesh, const RenderOptions& options, const ViewFrame& view,
                              int target_width, int target_height, int threads) {
    TriangleSource source;
    source.mesh = &mesh;
    source.show_leaves = options.show_leaves;
    source.cull_bark_back_faces = true;
    source.width = target_width;
    source.height = target_height;
    source.vertices.resize(mesh.positions.size());
    source.states.resize(mesh.positions.size());
    const float limit_x = guard_band * view.tan_half_width;
    const float limit_y = guard_band * view.tan_half_height;
    const auto vertex_count = static_cast<std::int64_t>(mesh.positions.size());
#pragma omp parallel for num_threads(threads) schedule(static)
    for (std::int64_t i = 0; i < vertex_count; ++i) {
        const auto index = static_cast<std::size_t>(i);
        const glm::vec3 p = mesh.positions[index];
        if (!is_finite(p)) {
            source.states[index] = not_finite;
            continue;
        }
        const glm::vec3 v = view.to_view(p);
        if (!(v.z >= view.near_distance) || std::abs(v.x) > limit_x * v.z ||
            std::abs(v.y) > limit_y * v.z) {
            source.states[index] = needs_clipping;
            continue;
        }
        const glm::vec2 s = view.to_screen(v);
        source.vertices[index] = {to_fixed(s.x), to_fixed(s.y), 1.0f / v.z};
        source.states[index] = projected;
    }

    // Inside when dot(plane, (x, y, z, 1)) >= 0.
    const std::array<glm::vec4, 5> planes = {
        glm::vec4(0, 0, 1, -view.near_distance), glm::vec4(-1, 0, limit_x, 0),
        glm::vec4(1, 0, limit_x, 0), glm::vec4(0, -1, limit_y, 0), glm::vec4(0, 1, limit_y, 0)};
    auto clip = [&](std::uint32_t t, std::vector<RasterTriangle>& out) {
        std::array<glm::vec3, 9> polygon, clipped;
        int count = 3;
        for (int k = 0; k < 3; ++k)
            polygon[k] = view.to_view(mesh.positions[mesh.indices[3 * t + k]]);
        for (const glm::vec4& plane : planes) {
            int kept = 0;
            for (int k = 0; k < count; ++k) {
                const glm::vec3 a = polygon[k], b = polygon[(k + 1) % count];
                const float da = glm::dot(glm::vec3(plane), a) + plane.w;
                const float db = glm::dot(glm::vec3(plane), b) + plane.w;
                if (da >= 0.0f) clipped[kept++] = a;
                if ((da >= 0.0f) != (db >= 0.0f)) clipped[kept++] = a + (b - a) * (da / (da - db));
            }
            count = kept;
            polygon = clipped;
            if (count < 3) return;
        }
        std::array<FixedVertex, 9> screen;
        for (int k = 0; k < count; ++k) {
            glm::vec3 v = polygon[k];
            v.z = std::max(v.z, view.near_distance);
            const glm::vec2 s = view.to_screen(v);
            screen[k] = {to_fixed(s.x), to_fixed(s.y), 1.0f / v.z};
        }
        const bool cull = !source.leaf(mesh.indices[3 * t]);
        for (int k = 1; k + 1 < count; ++k) {
            RasterTriangle piece;
            if (setup_triangle({screen[0], screen[k], screen[k + 1]}, t, cull, target_width,
                               target_height, piece))
                out.push_back(piece);
        }
    };
    // Few triangles need clipping; collect them per chunk, in chunk order.
    constexpr std::size_t chunk = 65536;
    const std::size_t triangle_count = mesh.triangle_count();
    const std::size_t chunks = (triangle_count + chunk - 1) / chunk;
    std::vector<std::vector<RasterTriangle>> pieces(chunks);
    const auto signed_chunks = static_cast<std::int64_t>(chunks);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
    for (std::int64_t c = 0; c < signed_chunks; ++c) {
        const std::size_t first = static_cast<std::size_t>(c) * chunk;
        for (std::size_t t = first; t < std::min(triangle_count, first + chunk); ++t) {
            const std::uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1],
                                cc = mesh.indices[3 * t + 2];
            const auto states =
                static_cast<std::uint8_t>(source.states[a] | source.states[b] | source.states[cc]);
            if (states != needs_clipping) continue;  // fine as it is, or not finite
            if (!options.show_leaves && source.leaf(a)) continue;
            clip(static_cast<std::uint32_t>(t), pieces[static_cast<std::size_t>(c)]);
        }
    }
    for (const auto& part : pieces)
        source.clipped.insert(source.clipped.end(), part.begin(), part.end());
    return source;
}

Lighting make_lighting(const RenderOptions& options) {
    Lighting light;
    light.to_sun = glm::normalize(options.light_direction);
    light.sun = glm::vec3(1.0f, 0.95f, 0.86f) * 2.4f;
    light.sky_top = srgb_to_linear(options.sky_top_colour);
    light.sky_horizon = srgb_to_linear(options.sky_horizon_colour);
    light.sky_ambient = glm::mix(light.sky_top, light.sky_horizon, 0.4f) * 1.2f;
    light.ground_albedo = srgb_to_linear(options.ground_colour);
    light.ground_bounce = light.ground_albedo * 0.45f;
    light.bark_albedo = srgb_to_linear(options.bark_colour);
    light.leaf_albedo = srgb_to_linear(options.leaf_colour);
    light.fill = glm::vec3(0.35f);
    return light;
}

// Linear light to display value: a soft shoulder instead of hard clipping, then sRGB.
// Scene light to display light: a soft shoulder instead of hard clipping. Applied per sample,
// before overlays and anti-aliasing, so that overlays keep their exact colours.
float tone_map(float linear) {
    constexpr float shoulder = 0.8f;
    if (linear <= shoulder) return std::max(linear, 0.0f);
    return shoulder +
           (1.0f - shoulder) * (1.0f - std::exp(-(linear - shoulder) / (1.0f - shoulder)));
}

glm::vec3 tone_map(glm::vec3 linear) {
    return {tone_map(linear.x), tone_map(linear.y), tone_map(linear.z)};
}

// Display light in [0,1] to 8-bit sRGB.
class DisplayEncoder {
public:
    DisplayEncoder() {
        for (std::size_t i = 0; i < table_.size(); ++i)
            table_[i] = 255.0f * linear_to_srgb(static_cast<float>(i) /
                                                static_cast<float>(table_.size() - 1));
    }
    // `dither` in [0,1) breaks up banding in the sky's gradient.
    std::uint8_t encode(float linear, float dither) const {
        // NaN (from absurd coordinates) shows as black rather than indexing anywhere.
        const float clamped = linear > 0.0f ? std::min(linear, 1.0f) : 0.0f;
        const float index = clamped * static_cast<float>(table_.size() - 1) + 0.5f;
        const float value = table_[static_cast<std::size_t>(index)] + dither;
        return static_cast<std::uint8_t>(std::clamp(value, 0.0f, 255.0f));
    }

private:
    std::array<float, 16384> table_{};
};

// Everything a tile needs, shared read-only by the threads.
struct TileJob {
    const Scene& scene;
    const ViewFrame& view;
    int samples;  // per pixel along each axis
    const TriangleSource& triangles;
    const TileBins& triangle_bins;
    const std::vector<OverlayStroke>& strokes;
    const TileBins& stroke_bins;
};

// One thread's buffers for one tile's samples.
struct TileScratch {
    std::vector<float> keys;
    std::vector<std::uint32_t> ids;
    std::vector<glm::vec3> colours;  // display light, after tone mapping
    // What the samples of the current pixel showed, to shade each surface once per pixel.
    std::vector<std::uint32_t> pixel_ids;
    std::vector<glm::vec3> pixel_colours;

    TileScratch(int tile_size, int samples)
        : keys(static_cast<std::size_t>(tile_size) * tile_size),
          ids(keys.size()),
          colours(keys.size()),
          pixel_ids(static_cast<std::size_t>(samples) * samples),
          pixel_colours(pixel_ids.size()) {}
};

constexpr std::uint32_t ground_id = no_triangle - 1;

// Colours of the samples of one pixel whose top-left sample is (px, py). Surfaces seen by
// several of its samples are shaded once, at the first of them (as multisampling does).
void shade_pixel(const TileJob& job, const RasterWindow& window, int px, int py,
                 TileScratch& scratch) {
    const Scene& scene = job.scene;
    int seen = 0;
    for (int sy = py; sy < py + job.samples; ++sy)
        for (int sx = px; sx < px + job.samples; ++sx) {
            const std::size_t at = static_cast<std::size_t>(sy - window.y0) * window.stride +
                                   static_cast<std::size_t>(sx - window.x0);
            const glm::vec3 ray =
                job.view.ray(static_cast<float>(sx) + 0.5f, static_cast<float>(sy) + 0.5f);
            std::uint32_t id = scratch.ids[at];
            float ground_depth = 0.0f;
            // The ground is a plane, intersected here rather than rasterised; its key lets
            // depth-tested overlays hide behind it.
            if (scene.ground && ray.y < 0.0f) {
                ground_depth = (scene.ground_y - job.view.eye.y) / ray.y;
                if (id == no_triangle || 1.0f / ground_depth > scratch.keys[at]) {
                    id = ground_id;
                    scratch.keys[at] = 1.0f / ground_depth;
                }
            }
            if (id == no_triangle) scratch.keys[at] = 0.0f;
            int cached = 0;
            while (cached < seen && scratch.pixel_ids[cached] != id)
                ++cached;
            if (cached < seen) {
                scratch.colours[at] = scratch.pixel_colours[cached];
                continue;
            }
            glm::vec3 colour;
            if (id == no_triangle)
                colour = sky_colour(scene, ray);
            else if (id == ground_id)
                colour = shade_ground(scene, job.view.eye + ray * ground_depth);
            else
                colour = shade_surface(scene, id, job.view.eye, ray);
            scratch.colours[at] = tone_map(colour);
            scratch.pixel_ids[seen] = id;
            scratch.pixel_colours[seen] = scratch.colours[at];
            ++seen;
        }
}

// Rasterises, shades, overlays and resolves one tile into its pixels of `image`.
void render_tile(const TileJob& job, int tile, TileScratch& scratch, Image& image) {
    static const DisplayEncoder encoder;
    const int samples = job.samples;
    const int tile_size = job.triangle_bins.tile_size;
    RasterWindow window;
    window.x0 = (tile % job.triangle_bins.tiles_x) * tile_size;
    window.y0 = (tile / job.triangle_bins.tiles_x) * tile_size;
    window.x1 = std::min(window.x0 + tile_size, job.triangles.width);
    window.y1 = std::min(window.y0 + tile_size, job.triangles.height);
    window.stride = static_cast<std::size_t>(tile_size);
    window.keys = scratch.keys.data();
    window.ids = scratch.ids.data();
    std::fill(scratch.keys.begin(), scratch.keys.end(), empty_key);
    std::fill(scratch.ids.begin(), scratch.ids.end(), no_triangle);
    rasterise_tile(job.triangles, job.triangle_bins.of(tile), window);

    for (int py = window.y0; py < window.y1; py += samples)
        for (int px = window.x0; px < window.x1; px += samples)
            shade_pixel(job, window, px, py, scratch);
    for (const std::uint32_t s : job.stroke_bins.of(tile))
        draw_stroke(job.strokes[s], window, scratch.colours.data());

    const float sample_weight = 1.0f / static_cast<float>(samples * samples);
    for (int py = window.y0; py < window.y1; py += samples)
        for (int px = window.x0; px < window.x1; px += samples) {
            glm::vec3 sum(0.0f);
            for (int sy = py; sy < py + samples; ++sy)
                for (int sx = px; sx < px + samples; ++sx)
                    sum +=
                        scratch.colours[static_cast<std::size_t>(sy - window.y0) * window.stride +
                                        static_cast<std::size_t>(sx - window.x0)];
            sum *= sample_weight;
            const int x = px / samples, y = py / samples;
            const std::uint32_t pixel_hash =
                hash32(static_cast<std::uint32_t>(y) * 65537u + static_cast<std::uint32_t>(x));
            std::uint8_t* out = &image.pixels[3 * (static_cast<std::size_t>(y) * image.width + x)];
            for (int c = 0; c < 3; ++c) {
                const float dither = static_cast<float>((pixel_hash >> (8 * c)) & 255u) / 256.0f;
                out[c] = encoder.encode(sum[c], dither);
            }
        }
}

}  // namespace

glm::vec<3, std::uint8_t> Image::at(int x, int y) const {
    const std::size_t i = 3 * (static_cast<std::size_t>(y) * width + x);
    return {pixels[i], pixels[i + 1], pixels[i + 2]};
}

Camera frame_points(std::span<const glm::vec3> points, float yaw_degrees, float pitch_degrees,
                    float aspect) {
    Camera camera;
    glm::vec3 lo(std::numeric_limits<float>::max()), hi(-std::numeric_limits<float>::max());
    std::vector<glm::vec3> finite;
    finite.reserve(points.size());
    for (const glm::vec3& p : points)
        if (is_finite(p)) {
            finite.push_back(p);
            lo = glm::min(lo, p);
            hi = glm::max(hi, p);
        }
    if (finite.empty()) {
        lo = hi = glm::vec3(0.0f);
        finite.push_back(lo);
    }
    if (!(aspect > 0.0f) || !std::isfinite(aspect)) aspect = 1.0f;
    const float to_radians = std::numbers::pi_v<float> / 180.0f;
    const float yaw = (std::isfinite(yaw_degrees) ? yaw_degrees : 0.0f) * to_radians;
    const float pitch =
        std::clamp(std::isfinite(pitch_degrees) ? pitch_degrees : 0.0f, -89.0f, 89.0f) * to_radians;
    const glm::vec3 toward_camera(std::sin(yaw) * std::cos(pitch), std::sin(pitch),
                                  std::cos(yaw) * std::cos(pitch));
    const glm::vec3 forward = -toward_camera;
    const glm::vec3 right = glm::normalize(glm::cross(forward, glm::vec3(0, 1, 0)));
    const glm::vec3 up = glm::cross(right, forward);

    // Use 90% of the half-frame: a margin around the tree.
    const float margin = 0.9f;
    const float tan_v = std::tan(0.5f * camera.vertical_fov_degrees * to_radians) * margin;
    const float tan_h = tan_v * aspect;
    const float size = std::max(glm::length(hi - lo), 1e-3f);
    glm::vec3 target = 0.5f * (lo + hi);
    float distance = size;
    float nearest = size;
    // Fit the distance, then centre the projection by moving the target sideways; a few rounds
    // converge because the sideways moves change the depths not at all.
    for (int round = 0; round < 6; ++round) {
        distance = 1e-3f * size;
        for (const glm::vec3& p : finite) {
            const glm::vec3 d = p - target;
            const float z = glm::dot(d, forward);
            distance = std::max({distance, std::abs(glm::dot(d, right)) / tan_h - z,
                                 std::abs(glm::dot(d, up)) / tan_v - z});
        }
        float min_x = std::numeric_limits<float>::max(), max_x = -min_x;
        float min_y = min_x, max_y = -min_x;
        nearest = std::numeric_limits<float>::max();
        for (const glm::vec3& p : finite) {
            const glm::vec3 d = p - target;
            const float depth = distance + glm::dot(d, forward);
            nearest = std::min(nearest, depth);
            const float x = glm::dot(d, right) / depth, y = glm::dot(d, up) / depth;
            min_x = std::min(min_x, x);
            max_x = std::max(max_x, x);
            min_y = std::min(min_y, y);
            max_y = std::max(max_y, y);
        }
        if (round == 5) break;
        target +=
            right * (0.5f * (min_x + max_x) * distance) + up * (0.5f * (min_y + max_y) * distance);
    }
    camera.target = target;
    camera.eye = target + toward_camera * distance;
    camera.up = up;
    camera.near_distance = std::clamp(0.1f * nearest, 1e-5f, 0.1f);
    return camera;
}

Camera frame_bounds(const Bounds& bounds, float yaw_degrees, float pitch_degrees, float aspect) {
    std::array<glm::vec3, 8> corners;
    for (int i = 0; i < 8; ++i)
        corners[i] = {(i & 1) ? bounds.max.x : bounds.min.x, (i & 2) ? bounds.max.y : bounds.min.y,
                      (i & 4) ? bounds.max.z : bounds.min.z};
    return frame_points(corners, yaw_degrees, pitch_degrees, aspect);
}

std::optional<glm::vec2> project_to_pixel(const Camera& camera, int width, int height,
                                          glm::vec3 point) {
    if (width < 1 || height < 1) return std::nullopt;
    const Result<ViewFrame> view =
        make_view_frame(camera, static_cast<float>(width), static_cast<float>(height));
    if (!view || !is_finite(point)) return std::nullopt;
    const glm::vec3 v = view->to_view(point);
    if (!(v.z >= view->near_distance)) return std::nullopt;
    return view->to_screen(v);
}

Result<Image> render_tree(const Mesh& mesh, const RenderOptions& options, const Camera& camera) {
    if (Status checked = check_inputs(mesh, options); !checked) return checked.error();
    const int samples = options.supersampling;
    const int target_width = options.width * samples;
    const int target_height = options.height * samples;
    Result<ViewFrame> made_view = make_view_frame(camera, static_cast<float>(target_width),
                                                  static_cast<float>(target_height));
    if (!made_view) return Error{"render_tree: " + made_view.error().message};
    const ViewFrame view = made_view.value();
    const int threads = thread_count_for(options);

    Scene scene;
    scene.mesh = &mesh;
    if (options.recompute_normals || mesh.normals.size() != mesh.positions.size()) {
        scene.derived_normals = smooth_normals(mesh);
        scene.normals = &scene.derived_normals;
    } else {
        scene.normals = &mesh.normals;
    }
    scene.light = make_lighting(options);
    const std::optional<Bounds> drawn = drawn_bounds(mesh, options.show_leaves);
    float lowest = 0.0f;
    if (drawn) lowest = drawn->min.y;
    scene.ground_y = options.ground_height.value_or(lowest);
    scene.ground = options.ground_plane && view.eye.y > scene.ground_y;
    scene.crown = estimate_crown(mesh, options.show_leaves, drawn);
    if (options.shadows && drawn) render_shadow_map(mesh, options, *drawn, threads, scene.shadow);

    const TriangleSource triangles =
        view_triangles(mesh, options, view, target_width, target_height, threads);
    const int tile_size = tile_pixels * samples;
    const TileBins triangle_bins = bin_triangles(triangles, tile_size, threads);
    const std::vector<OverlayStroke> strokes =
        overlay_strokes(options, view, target_width, target_height);
    const TileBins stroke_bins = bin_strokes(strokes, tile_size, target_width, target_height);

    Image image;
    image.width = options.width;
    image.height = options.height;
    image.pixels.assign(3 * static_cast<std::size_t>(image.width) * image.height, 0);
    const TileJob job{scene, view, samples, triangles, triangle_bins, strokes, stroke_bins};
    const int tile_count = triangle_bins.tiles_x * triangle_bins.tiles_y;
#pragma omp parallel num_threads(threads)
    {
        TileScratch scratch(tile_size, samples);
#pragma omp for schedule(dynamic, 1)
        for (int tile = 0; tile < tile_count; ++tile)
            render_tile(job, tile, scratch, image);
    }
    return image;
}

Status write_png(const Image& image, const std::string& path) {
    if (image.width < 1 || image.height < 1 ||
        image.pixels.size() != 3 * static_cast<std::size_t>(image.width) * image.height)
        return Error{path + ": cannot write an empty or malformed image (" +
                     std::to_string(image.width) + "x" + std::to_string(image.height) + ", " +
                     std::to_string(image.pixels.size()) + " bytes)"};
    AtomicFile file(path);
    errno = 0;
    if (!stbi_write_png(file.temp_path().c_str(), image.width, image.height, 3, image.pixels.data(),
                        3 * image.width))
        return Error{
            path + ": cannot write: " + (errno != 0 ? std::strerror(errno) : "PNG encoder failed")};
    return file.commit();
}

Image image_grid(const std::vector<Image>& images, int columns, int gap_pixels) {
    Image sheet;
    if (images.empty()) return sheet;
    columns = std::clamp(columns, 1, static_cast<int>(images.size()));
    gap_pixels = std::max(gap_pixels, 0);
    int cell_width = 0, cell_height = 0;
    for (const Image& image : images) {
        cell_width = std::max(cell_width, image.width);
        cell_height = std::max(cell_height, image.height);
    }
    const int rows = (static_cast<int>(images.size()) + columns - 1) / columns;
    const int used_columns = std::min(columns, static_cast<int>(images.size()));
    sheet.width = used_columns * cell_width + (used_columns - 1) * gap_pixels;
    sheet.height = rows * cell_height + (rows - 1) * gap_pixels;
    sheet.pixels.assign(3 * static_cast<std::size_t>(sheet.width) * sheet.height, 255);
    for (std::size_t i = 0; i < images.size(); ++i) {
        const Image& image = images[i];
        const int column = static_cast<int>(i) % columns, row = static_cast<int>(i) / columns;
        const int left = column * (cell_width + gap_pixels), top = row * (cell_height + gap_pixels);
        for (int y = 0; y < image.height; ++y)
            std::memcpy(&sheet.pixels[3 * (static_cast<std::size_t>(top + y) * sheet.width + left)],
                        &image.pixels[3 * static_cast<std::size_t>(y) * image.width],
                        3 * static_cast<std::size_t>(image.width));
    }
    return sheet;
}

Image side_by_side(const std::vector<Image>& images, int gap_pixels) {
    Image row;
    if (images.empty()) return row;
    gap_pixels = std::max(gap_pixels, 0);
    for (const Image& image : images) {
        row.width += image.width;
        row.height = std::max(row.height, image.height);
    }
    row.width += gap_pixels * (static_cast<int>(images.size()) - 1);
    row.pixels.assign(3 * static_cast<std::size_t>(row.width) * row.height, 255);
    int left = 0;
    for (const Image& image : images) {
        for (int y = 0; y < image.height; ++y)
            std::memcpy(&row.pixels[3 * (static_cast<std::size_t>(y) * row.width + left)],
                        &image.pixels[3 * static_cast<std::size_t>(y) * image.width],
                        3 * static_cast<std::size_t>(image.width));
        left += image.width + gap_pixels;
    }
    return row;
}

}  // namespace treecage
