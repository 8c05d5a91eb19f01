// The software renderer: pictures show the tree where the camera says, change where the mesh
// changes, light and shadow behave like light, output is deterministic, PNGs are valid.

#include "treecage/engine/software_renderer.hpp"

#include <gtest/gtest.h>
#include <stb/stb_image.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <glm/geometric.hpp>

#include "test_support.hpp"

namespace treecage {
namespace {

using test::small_tree;

// A small picture without ground or shadows: only the tree differs from the sky.
RenderOptions plain_options(int width = 200, int height = 150) {
    RenderOptions options;
    options.width = width;
    options.height = height;
    options.ground_plane = false;
    options.shadows = false;
    return options;
}

Image render_or_fail(const Mesh& mesh, const RenderOptions& options, const Camera& camera) {
    Result<Image> image = render_tree(mesh, options, camera);
    EXPECT_TRUE(image.ok()) << (image.ok() ? "" : image.error().message);
    return image.ok() ? std::move(image).value() : Image{};
}

int channel_difference(glm::vec<3, std::uint8_t> a, glm::vec<3, std::uint8_t> b) {
    return std::max({std::abs(int(a.x) - int(b.x)), std::abs(int(a.y) - int(b.y)),
                     std::abs(int(a.z) - int(b.z))});
}

float brightness(glm::vec<3, std::uint8_t> c) {
    return (float(c.x) + float(c.y) + float(c.z)) / 3.0f;
}

// Pixels where two pictures of the same size differ by more than `threshold` levels.
struct Mask {
    int count = 0;
    int min_x = std::numeric_limits<int>::max(), max_x = -1;
    int min_y = std::numeric_limits<int>::max(), max_y = -1;
    double centroid_x = 0.0, centroid_y = 0.0;
    std::vector<char> on;
};

Mask difference_mask(const Image& a, const Image& b, int threshold = 8) {
    Mask mask;
    EXPECT_EQ(a.width, b.width);
    EXPECT_EQ(a.height, b.height);
    mask.on.assign(static_cast<std::size_t>(a.width) * a.height, 0);
    for (int y = 0; y < a.height; ++y)
        for (int x = 0; x < a.width; ++x) {
            if (channel_difference(a.at(x, y), b.at(x, y)) <= threshold) continue;
            mask.on[static_cast<std::size_t>(y) * a.width + x] = 1;
            ++mask.count;
            mask.min_x = std::min(mask.min_x, x);
            mask.max_x = std::max(mask.max_x, x);
            mask.min_y = std::min(mask.min_y, y);
            mask.max_y = std::max(mask.max_y, y);
            mask.centroid_x += x + 0.5;
            mask.centroid_y += y + 0.5;
        }
    if (mask.count > 0) {
        mask.centroid_x /= mask.count;
        mask.centroid_y /= mask.count;
    }
    return mask;
}

// Pixel rectangle covering the projections of some vertices.
struct PixelBox {
    float min_x = std::numeric_limits<float>::max(), max_x = -std::numeric_limits<float>::max();
    float min_y = std::numeric_limits<float>::max(), max_y = -std::numeric_limits<float>::max();
    void add(glm::vec2 p) {
        min_x = std::min(min_x, p.x);
        max_x = std::max(max_x, p.x);
        min_y = std::min(min_y, p.y);
        max_y = std::max(max_y, p.y);
    }
    bool contains(int x, int y, float margin) const {
        const float left = float(x), top = float(y);
        return left + 1.0f > min_x - margin && left < max_x + margin &&
               top + 1.0f > min_y - margin && top < max_y + margin;
    }
};

PixelBox projected_box(const Camera& camera, int width, int height,
                       const std::vector<glm::vec3>& points) {
    PixelBox box;
    for (const glm::vec3& p : points) {
        const std::optional<glm::vec2> pixel = project_to_pixel(camera, width, height, p);
        EXPECT_TRUE(pixel.has_value());
        if (pixel) box.add(*pixel);
    }
    return box;
}

Mesh translated(Mesh mesh, glm::vec3 offset) {
    for (glm::vec3& p : mesh.positions)
        p += offset;
    return mesh;
}

glm::ivec2 pixel_of(const Camera& camera, int width, int height, glm::vec3 point) {
    const std::optional<glm::vec2> pixel = project_to_pixel(camera, width, height, point);
    EXPECT_TRUE(pixel.has_value());
    return pixel ? glm::ivec2(int(std::floor(pixel->x)), int(std::floor(pixel->y))) : glm::ivec2(0);
}

// A flat quad (two triangles, counter-clockwise seen from the side `u × v` points to).
void add_quad(Mesh& mesh, glm::vec3 centre, glm::vec3 u, glm::vec3 v, Material material,
              std::uint32_t branch = 0) {
    const auto first = static_cast<std::uint32_t>(mesh.positions.size());
    const glm::vec3 normal = glm::normalize(glm::cross(u, v));
    for (const glm::vec3 corner :
         {centre - u - v, centre + u - v, centre + u + v, centre - u + v}) {
        mesh.positions.push_back(corner);
        mesh.normals.push_back(normal);
        mesh.uvs.push_back({0.0f, 0.0f});
        mesh.branch_ids.push_back(branch);
        mesh.materials.push_back(material);
    }
    mesh.indices.insert(mesh.indices.end(),
                        {first, first + 1, first + 2, first, first + 2, first + 3});
}

// A few small trees with leaves: enough triangles and tiles to exercise the parallel passes.
Mesh small_grove() {
    Mesh grove;
    const Mesh tree = small_tree().mesh;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            const Mesh copy = translated(tree, glm::vec3(2.5f * float(i), 0.0f, -2.5f * float(j)));
            const auto offset = static_cast<std::uint32_t>(grove.positions.size());
            grove.positions.insert(grove.positions.end(), copy.positions.begin(),
                                   copy.positions.end());
            grove.normals.insert(grove.normals.end(), copy.normals.begin(), copy.normals.end());
            grove.uvs.insert(grove.uvs.end(), copy.uvs.begin(), copy.uvs.end());
            grove.branch_ids.insert(grove.branch_ids.end(), copy.branch_ids.begin(),
                                    copy.branch_ids.end());
            grove.materials.insert(grove.materials.end(), copy.materials.begin(),
                                   copy.materials.end());
            for (const std::uint32_t index : copy.indices)
                grove.indices.push_back(offset + index);
            for (int k = 0; k < 40; ++k) {
                const float a = 0.7f * float(k);
                const glm::vec3 centre(2.5f * float(i) + 0.8f * std::cos(a),
                                       2.2f + 0.02f * float(k),
                                       -2.5f * float(j) + 0.8f * std::sin(a));
                add_quad(grove, centre, glm::vec3(0.08f, 0.0f, 0.02f * std::sin(a)),
                         glm::vec3(0.0f, 0.05f, 0.04f), Material::leaf, std::uint32_t(k % 4));
            }
        }
    return grove;
}

Camera front_camera(const Mesh& mesh, const RenderOptions& options, float pitch = 10.0f) {
    return frame_bounds(mesh_bounds(mesh), 0.0f, pitch,
                        float(options.width) / float(options.height));
}

TEST(SoftwareRenderer, TreePixelsDifferFromTheBackground) {
    const Mesh mesh = small_tree().mesh;
    const RenderOptions options = plain_options();
    const Camera camera = front_camera(mesh, options);
    const Image tree = render_or_fail(mesh, options, camera);
    const Image empty = render_or_fail(Mesh{}, options, camera);
    ASSERT_EQ(tree.pixels.size(), 3u * 200u * 150u);
    const Mask mask = difference_mask(tree, empty);
    // The trunk alone is ~0.35 m wide and 3 m tall in a 4 m tall frame.
    EXPECT_GT(mask.count, 200 * 150 / 50);
    EXPECT_LT(mask.count, 200 * 150 / 2);
}

TEST(SoftwareRenderer, TreeAppearsWhereTheCameraProjectsIt) {
    const Mesh mesh = small_tree().mesh;
    const RenderOptions options = plain_options();
    for (const float yaw : {0.0f, 70.0f, 215.0f}) {
        const Camera camera = frame_bounds(mesh_bounds(mesh), yaw, 25.0f,
                                           float(options.width) / float(options.height));
        const Image tree = render_or_fail(mesh, options, camera);
        const Image empty = render_or_fail(Mesh{}, options, camera);
        const Mask mask = difference_mask(tree, empty);
        const PixelBox box = projected_box(camera, options.width, options.height, mesh.positions);
        // The silhouette spans the projected vertices, to within anti-aliasing.
        EXPECT_NEAR(mask.min_x, box.min_x, 2.0f) << "yaw " << yaw;
        EXPECT_NEAR(mask.max_x + 1, box.max_x, 2.0f) << "yaw " << yaw;
        EXPECT_NEAR(mask.min_y, box.min_y, 2.0f) << "yaw " << yaw;
        EXPECT_NEAR(mask.max_y + 1, box.max_y, 2.0f) << "yaw " << yaw;
        // A point on the trunk's axis is bark-coloured: reddish brown, not sky blue.
        const glm::ivec2 trunk = pixel_of(camera, options.width, options.height, {0, 0.8f, 0});
        const auto colour = tree.at(trunk.x, trunk.y);
        EXPECT_TRUE(mask.on[std::size_t(trunk.y) * options.width + trunk.x]) << "yaw " << yaw;
        EXPECT_GT(colour.x, colour.z) << "yaw " << yaw;
    }
}

TEST(SoftwareRenderer, OffCentreCameraPutsEveryVertexOnTheTree) {
    const Mesh mesh = small_tree().mesh;
    const RenderOptions options = plain_options();
    Camera camera;  // looking past the tree: it sits left of the centre, not mirror-symmetric
    camera.eye = {1.2f, 1.5f, 10.0f};
    camera.target = {1.6f, 1.0f, 0.0f};
    const Image tree = render_or_fail(mesh, options, camera);
    const Mask mask = difference_mask(tree, render_or_fail(Mesh{}, options, camera));
    ASSERT_GT(mask.count, 100);
    const PixelBox box = projected_box(camera, options.width, options.height, mesh.positions);
    EXPECT_NEAR(mask.min_x, box.min_x, 2.0f);
    EXPECT_NEAR(mask.max_x + 1, box.max_x, 2.0f);
    EXPECT_NEAR(mask.min_y, box.min_y, 2.0f);
    EXPECT_NEAR(mask.max_y + 1, box.max_y, 2.0f);
    // Every vertex in the picture lands on (or beside) a pixel of the tree.
    int missed = 0;
    for (const glm::vec3& p : mesh.positions) {
        const glm::ivec2 at = pixel_of(camera, options.width, options.height, p);
        bool near_tree = false;
        for (int dy = -1; dy <= 1; ++dy)
            for (int dx = -1; dx <= 1; ++dx) {
                const int x = at.x + dx, y = at.y + dy;
                if (x < 0 || y < 0 || x >= options.width || y >= options.height) continue;
                near_tree = near_tree || mask.on[std::size_t(y) * options.width + x];
            }
        if (at.x >= 1 && at.y >= 1 && at.x < options.width - 1 && at.y < options.height - 1 &&
            !near_tree)
            ++missed;
    }
    EXPECT_EQ(missed, 0);
}

TEST(SoftwareRenderer, TessellatedWallHasNoCracks) {
    // A wall of small irregular triangles filling the view: neighbours must share their edges
    // exactly, or sky shows through.
    Mesh wall;
    const int cells = 60;
    auto jitter = [](int i, int j) {
        return 0.3f * std::sin(float(i * 7 + j * 13)) / float(cells);
    };
    for (int j = 0; j <= cells; ++j)
        for (int i = 0; i <= cells; ++i) {
            const bool border = i == 0 || j == 0 || i == cells || j == cells;
            const float x = -2.0f + 4.0f * float(i) / cells + (border ? 0.0f : jitter(i, j));
            const float y = -2.0f + 4.0f * float(j) / cells + (border ? 0.0f : jitter(j, i));
            wall.positions.push_back({x, y + 1.0f, 0.0f});
            wall.normals.push_back({0, 0, 1});
            wall.materials.push_back(Material::bark);
        }
    for (int j = 0; j < cells; ++j)
        for (int i = 0; i < cells; ++i) {
            const auto a = std::uint32_t(j * (cells + 1) + i), b = a + 1,
                       c = a + std::uint32_t(cells + 1), d = c + 1;
            if ((i + j) % 2 == 0)
                wall.indices.insert(wall.indices.end(), {a, b, d, a, d, c});
            else
                wall.indices.insert(wall.indices.end(), {a, b, c, b, d, c});
        }
    RenderOptions options = plain_options(160, 120);
    Camera camera;
    camera.eye = {0.1f, 1.05f, 3.0f};
    camera.target = {0.0f, 1.0f, 0.0f};
    for (const int samples : {1, 2}) {
        options.supersampling = samples;
        const Image image = render_or_fail(wall, options, camera);
        const auto reference = image.at(80, 60);
        int cracks = 0;
        for (int y = 0; y < options.height; ++y)
            for (int x = 0; x < options.width; ++x)
                if (channel_difference(image.at(x, y), reference) > 6) ++cracks;
        EXPECT_EQ(cracks, 0) << samples << "x" << samples << " samples";
    }
}

TEST(SoftwareRenderer, HugeFloorFarOffToTheSidesIsClipped) {
    // A floor from 10 to 100 m ahead, reaching a million frames to the sides (unevenly, so
    // that an overflow cannot cancel out): its corners must be clipped to a guard band, not
    // converted to fixed point as they are.
    Mesh floor;
    add_quad(floor, {4e6f, 0, -55}, {1e7f, 0, 0}, {0, 0, -45}, Material::bark);
    const RenderOptions options = plain_options();
    Camera camera;
    camera.eye = {0, 1, 0};
    camera.target = {0, 0.9f, -10};
    const Image image = render_or_fail(floor, options, camera);
    const auto near_edge = project_to_pixel(camera, options.width, options.height, {0, 0, -10});
    const auto far_edge = project_to_pixel(camera, options.width, options.height, {0, 0, -100});
    ASSERT_TRUE(near_edge && far_edge);
    const auto floor_colour = image.at(options.width / 2, int(0.5f * (near_edge->y + far_edge->y)));
    int wrong = 0;
    for (int y = 0; y < options.height; ++y) {
        const float centre = float(y) + 0.5f;
        if (std::abs(centre - near_edge->y) < 2.0f || std::abs(centre - far_edge->y) < 2.0f)
            continue;
        const bool on_floor = centre > far_edge->y && centre < near_edge->y;
        for (int x = 0; x < options.width; ++x) {
            // The floor is flat and evenly lit; elsewhere is sky.
            const int difference = channel_difference(image.at(x, y), floor_colour);
            if (on_floor ? difference > 6 : difference < 30) ++wrong;
        }
    }
    EXPECT_EQ(wrong, 0);
}

TEST(SoftwareRenderer, WallPassingBehindTheCameraIsClippedAtTheNearPlane) {
    // A wall on the left running from 20 m ahead to 5 m behind the eye.
    Mesh wall;
    add_quad(wall, {-1, 1, -7.5f}, {0, 0, -12.5f}, {0, 1, 0}, Material::bark);
    const RenderOptions options = plain_options();
    Camera camera;
    camera.eye = {0, 1, 0};
    camera.target = {0, 1, -10};
    const Mask mask = difference_mask(render_or_fail(wall, options, camera),
                                      render_or_fail(Mesh{}, options, camera));
    // Right of the centre there is no wall; at the left edge, 2.8 m ahead, there is.
    int right = 0;
    for (int y = 0; y < options.height; ++y)
        for (int x = options.width / 2 + 1; x < options.width; ++x)
            right += mask.on[std::size_t(y) * options.width + x];
    EXPECT_EQ(right, 0);
    for (const int y : {10, options.height / 2, options.height - 10})
        EXPECT_TRUE(mask.on[std::size_t(y) * options.width]) << y;
    EXPECT_GT(mask.count, options.width * options.height / 5);
}

TEST(SoftwareRenderer, MeshMovedLeftAppearsFurtherLeft) {
    const Mesh mesh = small_tree().mesh;
    const Mesh moved = translated(mesh, {-1.0f, 0.0f, 0.0f});
    RenderOptions options = plain_options();
    Bounds both = mesh_bounds(mesh);
    both.min.x -= 1.0f;
    const Camera camera =
        frame_bounds(both, 0.0f, 0.0f, float(options.width) / float(options.height));
    const Image empty = render_or_fail(Mesh{}, options, camera);
    const Mask here = difference_mask(render_or_fail(mesh, options, camera), empty);
    const Mask there = difference_mask(render_or_fail(moved, options, camera), empty);
    ASSERT_GT(here.count, 100);
    ASSERT_NEAR(there.count, here.count, here.count / 5);
    // The shift on screen is that of a point at the tree's depth moved by 1 m.
    const glm::ivec2 a = pixel_of(camera, options.width, options.height, {0, 1.5f, 0});
    const glm::ivec2 b = pixel_of(camera, options.width, options.height, {-1, 1.5f, 0});
    EXPECT_LT(b.x, a.x - 10);
    EXPECT_NEAR(there.centroid_x - here.centroid_x, b.x - a.x, 2.0);
    EXPECT_NEAR(there.centroid_y, here.centroid_y, 1.0);
}

TEST(SoftwareRenderer, ChangingOneBranchChangesOnlyItsPixels) {
    const TreeModel model = small_tree();
    Mesh bent = model.mesh;
    // Swing branch 2 (the limb to the upper left) further left.
    std::vector<glm::vec3> before, after;
    for (std::size_t v = 0; v < bent.positions.size(); ++v)
        if (bent.branch_ids[v] == 2) {
            before.push_back(bent.positions[v]);
            const float lift = bent.positions[v].y - 2.4f;
            bent.positions[v] += glm::vec3(-0.6f * lift, -0.2f * lift, 0.0f);
            after.push_back(bent.positions[v]);
        }
    const RenderOptions options = plain_options();
    Bounds bounds = mesh_bounds(model.mesh);
    bounds.min.x -= 1.0f;
    const Camera camera =
        frame_bounds(bounds, 0.0f, 10.0f, float(options.width) / float(options.height));
    const Mask changed = difference_mask(render_or_fail(model.mesh, options, camera),
                                         render_or_fail(bent, options, camera));
    EXPECT_GT(changed.count, 30);
    const PixelBox old_place = projected_box(camera, options.width, options.height, before);
    const PixelBox new_place = projected_box(camera, options.width, options.height, after);
    int outside = 0;
    for (int y = 0; y < options.height; ++y)
        for (int x = 0; x < options.width; ++x)
            if (changed.on[std::size_t(y) * options.width + x] && !old_place.contains(x, y, 2.0f) &&
                !new_place.contains(x, y, 2.0f))
                ++outside;
    EXPECT_EQ(outside, 0);
}

TEST(SoftwareRenderer, SameInputSameBytesForAnyThreadCount) {
    const Mesh grove = small_grove();
    RenderOptions options;
    options.width = 320;
    options.height = 180;
    options.shadow_map_size = 512;
    LineSet cage;
    cage.positions = {{-0.5f, 0, -0.5f}, {0.5f, 0, -0.5f}, {0.5f, 3, 0.5f}, {-0.5f, 3, 0.5f}};
    cage.segments = {0, 1, 1, 2, 2, 3, 3, 0};
    cage.occluded_opacity = 0.3f;
    options.line_sets = {cage};
    options.markers = {{0, 1, 0}, {2.5f, 2, -2.5f}};
    const Camera camera = frame_bounds(mesh_bounds(grove), 30.0f, 25.0f, 16.0f / 9.0f);
    options.thread_count = 1;
    const Image one = render_or_fail(grove, options, camera);
    for (const int threads : {2, 3}) {
        options.thread_count = threads;
        const Image many = render_or_fail(grove, options, camera);
        EXPECT_TRUE(one.pixels == many.pixels) << threads << " threads";
    }
}

TEST(SoftwareRenderer, NearerSurfaceWinsWhateverTheTriangleOrder) {
    Mesh front_first, back_first;
    const glm::vec3 u(0.5f, 0, 0), v(0, 0.5f, 0);
    add_quad(front_first, {0, 1, 0.3f}, u, v, Material::leaf);
    add_quad(front_first, {0, 1, 0.0f}, 2.0f * u, 2.0f * v, Material::bark);
    add_quad(back_first, {0, 1, 0.0f}, 2.0f * u, 2.0f * v, Material::bark);
    add_quad(back_first, {0, 1, 0.3f}, u, v, Material::leaf);
    const RenderOptions options = plain_options();
    Camera camera;
    camera.eye = {0, 1, 5};
    camera.target = {0, 1, 0};
    const Image a = render_or_fail(front_first, options, camera);
    const Image b = render_or_fail(back_first, options, camera);
    EXPECT_TRUE(a.pixels == b.pixels);
    const glm::ivec2 centre = pixel_of(camera, options.width, options.height, {0, 1, 0.3f});
    const auto leaf = a.at(centre.x, centre.y);
    EXPECT_GT(leaf.y, leaf.x);  // green in front
    const glm::ivec2 rim = pixel_of(camera, options.width, options.height, {0.75f, 1, 0});
    const auto bark = a.at(rim.x, rim.y);
    EXPECT_GT(bark.x, bark.y);  // brown around it
}

TEST(SoftwareRenderer, LeavesAreTwoSidedBarkShowsOnlyItsFront) {
    const RenderOptions options = plain_options();
    Camera camera;
    camera.eye = {0, 1, 5};
    camera.target = {0, 1, 0};
    const Image empty = render_or_fail(Mesh{}, options, camera);
    auto pixels_drawn = [&](Material material, bool facing_camera) {
        Mesh quad;
        const glm::vec3 u(0.5f, 0, 0), v(0, 0.5f, 0);
        add_quad(quad, {0, 1, 0}, facing_camera ? u : -u, v, material);
        return difference_mask(render_or_fail(quad, options, camera), empty).count;
    };
    EXPECT_GT(pixels_drawn(Material::bark, true), 400);
    EXPECT_EQ(pixels_drawn(Material::bark, false), 0);
    EXPECT_GT(pixels_drawn(Material::leaf, true), 400);
    EXPECT_EQ(pixels_drawn(Material::leaf, false), pixels_drawn(Material::leaf, true));
}

TEST(SoftwareRenderer, SupersamplingBlendsEdgePixels) {
    // A tilted square: its edges cross pixels at every phase.
    Mesh square;
    add_quad(square, {0, 1, 0}, {0.6f, 0.25f, 0}, {-0.25f, 0.6f, 0}, Material::bark);
    RenderOptions options = plain_options(120, 90);
    Camera camera;
    camera.eye = {0, 1, 5};
    camera.target = {0, 1, 0};
    auto blended_pixels = [&](int samples) {
        options.supersampling = samples;
        const Image image = render_or_fail(square, options, camera);
        const Image sky = render_or_fail(Mesh{}, options, camera);
        // Fully covered pixels differ from the sky by about `contrast`, empty ones by nothing;
        // only partly covered ones lie clearly in between.
        const int contrast = channel_difference(image.at(60, 45), sky.at(60, 45));
        int blended = 0;
        for (int y = 0; y < options.height; ++y)
            for (int x = 0; x < options.width; ++x) {
                const int difference = channel_difference(image.at(x, y), sky.at(x, y));
                if (difference > 2 && difference < contrast * 6 / 10) ++blended;
            }
        return blended;
    };
    EXPECT_EQ(blended_pixels(1), 0);
    EXPECT_GT(blended_pixels(2), 60);  // the edges are ~4 × 45 pixels long
}

TEST(SoftwareRenderer, RecomputedNormalsFollowThePositions) {
    Mesh square;
    add_quad(square, {0, 1, 0}, {0.5f, 0, 0}, {0, 0.5f, 0}, Material::bark);
    for (glm::vec3& n : square.normals)
        n = {1, 0, 0};  // stale: sideways
    RenderOptions options = plain_options(80, 60);
    options.light_direction = {0, 0, 1};  // from the camera's side, straight at the square
    Camera camera;
    camera.eye = {0, 1, 5};
    camera.target = {0, 1, 0};
    const Image stale = render_or_fail(square, options, camera);
    options.recompute_normals = true;
    const Image recomputed = render_or_fail(square, options, camera);
    EXPECT_GT(brightness(recomputed.at(40, 30)), 1.5f * brightness(stale.at(40, 30)));
    options.recompute_normals = false;
    square.normals.clear();  // missing normals are derived the same way
    EXPECT_TRUE(render_or_fail(square, options, camera).pixels == recomputed.pixels);
}

TEST(SoftwareRenderer, ShowLeavesOffHidesLeaves) {
    Mesh mesh = small_tree().mesh;
    add_quad(mesh, {-1.2f, 1.0f, 0.0f}, {0.3f, 0, 0}, {0, 0.3f, 0}, Material::leaf);
    RenderOptions options = plain_options();
    const Camera camera = front_camera(mesh, options);
    const Image with_leaves = render_or_fail(mesh, options, camera);
    options.show_leaves = false;
    const Image without = render_or_fail(mesh, options, camera);
    const Mask leaf = difference_mask(with_leaves, without);
    const glm::ivec2 centre = pixel_of(camera, options.width, options.height, {-1.2f, 1, 0});
    EXPECT_GT(leaf.count, 50);
    EXPECT_TRUE(leaf.on[std::size_t(centre.y) * options.width + centre.x]);
    const auto green = with_leaves.at(centre.x, centre.y);
    EXPECT_GT(green.y, green.x);
    EXPECT_GT(green.y, green.z);
}

TEST(SoftwareRenderer, SunShadowDarkensTheGroundBehindTheTrunk) {
    const Mesh mesh = small_tree().mesh;
    RenderOptions options = plain_options(240, 180);
    options.ground_plane = true;
    const glm::vec3 to_sun = glm::normalize(options.light_direction);
    // Where the sun's ray through a point of the trunk's axis meets the ground (y = 0), and
    // the mirror image of that spot in front of the tree, which nothing shades.
    const glm::vec3 axis(0.0f, 1.0f, 0.0f);
    const glm::vec3 shaded = axis - to_sun * (axis.y / to_sun.y);
    const glm::vec3 open(-shaded.x, 0.0f, -shaded.z);
    Bounds bounds = mesh_bounds(mesh);
    bounds.min = glm::min(bounds.min, glm::min(shaded, open));
    bounds.max = glm::max(bounds.max, glm::max(shaded, open));
    const Camera camera = frame_bounds(bounds, 0.0f, 35.0f, 240.0f / 180.0f);
    const Image lit = render_or_fail(mesh, options, camera);
    options.shadows = true;
    const Image shadowed = render_or_fail(mesh, options, camera);
    const glm::ivec2 s = pixel_of(camera, options.width, options.height, shaded);
    const glm::ivec2 o = pixel_of(camera, options.width, options.height, open);
    EXPECT_LT(brightness(shadowed.at(s.x, s.y)), 0.75f * brightness(lit.at(s.x, s.y)));
    EXPECT_NEAR(brightness(shadowed.at(o.x, o.y)), brightness(lit.at(o.x, o.y)), 2.0f);
}

TEST(SoftwareRenderer, SunSideOfTheTrunkIsBrighterThanTheShadeSide) {
    const Mesh mesh = small_tree().mesh;
    RenderOptions options = plain_options();
    options.light_direction = {1.0f, 0.3f, 0.0f};  // low sun from +X
    Camera camera;
    camera.eye = {0, 1, 6};
    camera.target = {0, 1, 0};
    const Image image = render_or_fail(mesh, options, camera);
    const glm::ivec2 sunny = pixel_of(camera, options.width, options.height, {0.12f, 0.7f, 0.1f});
    const glm::ivec2 shade = pixel_of(camera, options.width, options.height, {-0.12f, 0.7f, 0.1f});
    EXPECT_GT(brightness(image.at(sunny.x, sunny.y)),
              1.5f * brightness(image.at(shade.x, shade.y)));
}

TEST(SoftwareRenderer, EmptyMeshGivesSkyAboveAndGroundBelow) {
    RenderOptions options = plain_options();
    options.ground_plane = true;
    Camera camera;
    camera.eye = {0, 1.5f, 10};
    camera.target = {0, 1.5f, 0};
    const Image image = render_or_fail(Mesh{}, options, camera);
    const auto sky = image.at(100, 0);
    const auto ground = image.at(100, 149);
    EXPECT_GT(sky.z, sky.x);        // blue
    EXPECT_GT(ground.y, ground.z);  // grey-green
    EXPECT_GT(channel_difference(sky, ground), 20);
}

TEST(SoftwareRenderer, NonFiniteTrianglesAreSkipped) {
    Mesh mesh = small_tree().mesh;
    const RenderOptions options = plain_options();
    const Camera camera = front_camera(mesh, options);
    const Image whole = render_or_fail(mesh, options, camera);
    mesh.positions[3] = glm::vec3(std::numeric_limits<float>::quiet_NaN());
    mesh.positions[40].x = std::numeric_limits<float>::infinity();
    const Image holed = render_or_fail(mesh, options, camera);
    const Image empty = render_or_fail(Mesh{}, options, camera);
    EXPECT_GT(difference_mask(holed, empty).count, difference_mask(whole, empty).count * 9 / 10);
    for (glm::vec3& p : mesh.positions)
        p = glm::vec3(std::numeric_limits<float>::quiet_NaN());
    EXPECT_TRUE(render_or_fail(mesh, options, camera).pixels == empty.pixels);
}

TEST(SoftwareRenderer, BadInputIsAnErrorNotACrash) {
    const Mesh mesh = small_tree().mesh;
    const Camera camera = frame_bounds(mesh_bounds(mesh), 0.0f, 0.0f, 1.0f);
    auto error_of = [&](const Mesh& m, const RenderOptions& o, const Camera& c) {
        const Result<Image> image = render_tree(m, o, c);
        return image.ok() ? std::string() : image.error().message;
    };
    RenderOptions options = plain_options();
    options.width = 0;
    EXPECT_NE(error_of(mesh, options, camera).find("image size 0x150"), std::string::npos);
    options = plain_options();
    options.height = -3;
    EXPECT_NE(error_of(mesh, options, camera).find("image size"), std::string::npos);
    options = plain_options();
    options.supersampling = 5;
    EXPECT_NE(error_of(mesh, options, camera).find("supersampling"), std::string::npos);
    options = plain_options();

    Mesh broken = mesh;
    broken.indices[7] = 100000;
    EXPECT_NE(error_of(broken, options, camera).find("triangle 2: index 100000 out of range"),
              std::string::npos);
    broken = mesh;
    broken.indices.pop_back();
    EXPECT_NE(error_of(broken, options, camera).find("not a multiple of 3"), std::string::npos);
    broken = mesh;
    broken.materials.pop_back();
    EXPECT_NE(error_of(broken, options, camera).find("materials"), std::string::npos);

    Camera degenerate = camera;
    degenerate.target = degenerate.eye;
    EXPECT_NE(error_of(mesh, options, degenerate).find("camera"), std::string::npos);
    degenerate = camera;
    degenerate.up = degenerate.target - degenerate.eye;
    EXPECT_NE(error_of(mesh, options, degenerate).find("up is parallel"), std::string::npos);
    degenerate = camera;
    degenerate.vertical_fov_degrees = 0.0f;
    EXPECT_NE(error_of(mesh, options, degenerate).find("field of view"), std::string::npos);

    LineSet lines;
    lines.positions = {{0, 0, 0}};
    lines.segments = {0, 1};
    options.line_sets = {lines};
    EXPECT_NE(error_of(mesh, options, camera).find("line set 0: segment 0: index 1"),
              std::string::npos);
    options.line_sets[0].segments = {0, 0};
    options.line_sets[0].width_pixels = std::numeric_limits<float>::quiet_NaN();
    EXPECT_NE(error_of(mesh, options, camera).find("line set 0: width"), std::string::npos);
    options.line_sets.clear();
    options.marker_radius_pixels = -1.0f;
    EXPECT_NE(error_of(mesh, options, camera).find("marker radius"), std::string::npos);
}

TEST(SoftwareRenderer, LinesShowTheirColourAndHideBehindTheTreeWhenDepthTested) {
    const Mesh mesh = small_tree().mesh;
    RenderOptions options = plain_options();
    const Camera camera = front_camera(mesh, options, 0.0f);
    const Image bare = render_or_fail(mesh, options, camera);
    LineSet line;
    line.positions = {{-1.5f, 1.0f, 0.0f}, {1.5f, 1.0f, 0.0f}};  // through the trunk's axis
    line.segments = {0, 1};
    line.colour = {0.0f, 0.0f, 1.0f};
    line.width_pixels = 3.0f;
    options.line_sets = {line};
    const glm::ivec2 open = pixel_of(camera, options.width, options.height, {-1.0f, 1.0f, 0});
    const glm::ivec2 trunk = pixel_of(camera, options.width, options.height, {0.0f, 1.0f, 0});
    const glm::vec<3, std::uint8_t> blue(0, 0, 255);

    const Image over = render_or_fail(mesh, options, camera);
    EXPECT_LE(channel_difference(over.at(open.x, open.y), blue), 2);
    EXPECT_LE(channel_difference(over.at(trunk.x, trunk.y), blue), 2);

    options.line_sets[0].occluded_opacity = 0.0f;
    const Image tested = render_or_fail(mesh, options, camera);
    EXPECT_LE(channel_difference(tested.at(open.x, open.y), blue), 2);
    EXPECT_EQ(tested.at(trunk.x, trunk.y), bare.at(trunk.x, trunk.y));
}

TEST(SoftwareRenderer, MarkersAreRedDotsAtTheirProjection) {
    const Mesh mesh = small_tree().mesh;
    RenderOptions options = plain_options();
    const glm::vec3 point(-0.8f, 0.6f, 0.0f);
    options.markers = {point};
    const Camera camera = front_camera(mesh, options);
    const Image image = render_or_fail(mesh, options, camera);
    const glm::ivec2 at = pixel_of(camera, options.width, options.height, point);
    const auto centre = image.at(at.x, at.y);
    EXPECT_GT(centre.x, 200);
    EXPECT_LT(centre.y, 60);
    EXPECT_LT(centre.z, 60);
    const auto away = image.at(at.x + 10, at.y);
    EXPECT_LT(away.x, away.z);  // sky again
}

TEST(SoftwareRenderer, FrameBoundsShowsTheWholeBoxAndFillsThePicture) {
    const Bounds bounds{{-1.0f, 0.0f, -0.5f}, {2.0f, 4.0f, 1.0f}};
    for (const float aspect : {16.0f / 9.0f, 1.0f, 0.6f})
        for (const float yaw : {0.0f, 45.0f, 90.0f, 200.0f})
            for (const float pitch : {-10.0f, 0.0f, 20.0f, 60.0f}) {
                const Camera camera = frame_bounds(bounds, yaw, pitch, aspect);
                const int height = 300;
                const int width = int(std::lround(aspect * height));
                PixelBox box;
                for (int i = 0; i < 8; ++i) {
                    const glm::vec3 corner((i & 1) ? bounds.max.x : bounds.min.x,
                                           (i & 2) ? bounds.max.y : bounds.min.y,
                                           (i & 4) ? bounds.max.z : bounds.min.z);
                    const auto pixel = project_to_pixel(camera, width, height, corner);
                    ASSERT_TRUE(pixel.has_value());
                    box.add(*pixel);
                }
                const std::string where = "aspect " + std::to_string(aspect) + " yaw " +
                                          std::to_string(yaw) + " pitch " + std::to_string(pitch);
                EXPECT_GE(box.min_x, 0.0f) << where;
                EXPECT_LE(box.max_x, float(width)) << where;
                EXPECT_GE(box.min_y, 0.0f) << where;
                EXPECT_LE(box.max_y, float(height)) << where;
                EXPECT_GT(std::max((box.max_x - box.min_x) / float(width),
                                   (box.max_y - box.min_y) / float(height)),
                          0.85f)
                    << where;
                // Centred.
                EXPECT_NEAR(box.min_x + box.max_x, float(width), 0.02f * float(width)) << where;
                EXPECT_NEAR(box.min_y + box.max_y, float(height), 0.02f * float(height)) << where;
            }
}

TEST(SoftwareRenderer, ProjectToPixelMapsTheTargetToTheCentre) {
    Camera camera;
    camera.eye = {3, 2, 5};
    camera.target = {0.5f, 1, -1};
    const auto centre = project_to_pixel(camera, 640, 480, camera.target);
    ASSERT_TRUE(centre.has_value());
    EXPECT_NEAR(centre->x, 320.0f, 1e-3f);
    EXPECT_NEAR(centre->y, 240.0f, 1e-3f);
    // Behind the camera: nothing.
    EXPECT_FALSE(project_to_pixel(camera, 640, 480, 2.0f * camera.eye - camera.target));
    // Up in the world is up in the picture.
    const auto higher = project_to_pixel(camera, 640, 480, camera.target + glm::vec3(0, 0.5f, 0));
    ASSERT_TRUE(higher.has_value());
    EXPECT_LT(higher->y, centre->y);
}

TEST(SoftwareRenderer, WritePngWritesAPngThatReadsBackTheSame) {
    test::ScratchDir scratch("software-renderer-png");
    const Mesh mesh = small_tree().mesh;
    RenderOptions options = plain_options(97, 61);  // odd sizes: no row padding assumptions
    options.ground_plane = true;
    const Image image = render_or_fail(mesh, options, front_camera(mesh, options));
    const std::string path = scratch.file("tree.png");
    const Status written = write_png(image, path);
    ASSERT_TRUE(written.ok()) << written.error().message;

    std::ifstream file(path, std::ios::binary);
    std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(file)),
                                     std::istreambuf_iterator<char>());
    ASSERT_GT(bytes.size(), 33u);
    const std::array<unsigned char, 8> signature = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    EXPECT_TRUE(std::equal(signature.begin(), signature.end(), bytes.begin()));
    auto big_endian = [&](std::size_t at) {
        return (std::uint32_t(bytes[at]) << 24) | (std::uint32_t(bytes[at + 1]) << 16) |
               (std::uint32_t(bytes[at + 2]) << 8) | std::uint32_t(bytes[at + 3]);
    };
    EXPECT_EQ(big_endian(16), 97u);  // IHDR width
    EXPECT_EQ(big_endian(20), 61u);  // IHDR height

    int width = 0, height = 0, channels = 0;
    unsigned char* decoded = stbi_load(path.c_str(), &width, &height, &channels, 3);
    ASSERT_NE(decoded, nullptr);
    EXPECT_EQ(width, 97);
    EXPECT_EQ(height, 61);
    EXPECT_TRUE(std::equal(image.pixels.begin(), image.pixels.end(), decoded));
    stbi_image_free(decoded);
    // Only the PNG: no temporary file left beside it.
    EXPECT_EQ(std::distance(std::filesystem::directory_iterator(scratch.path()),
                            std::filesystem::directory_iterator()),
              1);
}

TEST(SoftwareRenderer, WritePngToAnUnwritablePathIsAnErrorAndLeavesNoFile) {
    test::ScratchDir scratch("software-renderer-unwritable");
    Image image;
    image.width = 4;
    image.height = 3;
    image.pixels.assign(36, 128);

    const std::string missing = scratch.file("no/such/folder/out.png");
    const Status no_folder = write_png(image, missing);
    ASSERT_FALSE(no_folder.ok());
    EXPECT_NE(no_folder.error().message.find(missing), std::string::npos);

    // A folder in the way of the target: the encoder succeeds, the final rename fails.
    const std::string occupied = scratch.file("occupied");
    std::filesystem::create_directories(occupied + "/inside");
    const Status blocked = write_png(image, occupied);
    ASSERT_FALSE(blocked.ok());
    EXPECT_NE(blocked.error().message.find(occupied), std::string::npos);
    std::vector<std::string> names;
    for (const auto& entry : std::filesystem::directory_iterator(scratch.path()))
        names.push_back(entry.path().filename().string());
    EXPECT_EQ(names, std::vector<std::string>{"occupied"});

    const Status empty = write_png(Image{}, scratch.file("empty.png"));
    EXPECT_FALSE(empty.ok());
    EXPECT_FALSE(std::filesystem::exists(scratch.file("empty.png")));
}

Image solid(int width, int height, std::uint8_t value) {
    Image image;
    image.width = width;
    image.height = height;
    image.pixels.assign(3 * std::size_t(width) * height, value);
    return image;
}

TEST(SoftwareRenderer, SideBySidePlacesImagesLeftToRight) {
    const Image row = side_by_side({solid(3, 2, 10), solid(4, 5, 20)}, 1);
    EXPECT_EQ(row.width, 3 + 1 + 4);
    EXPECT_EQ(row.height, 5);
    EXPECT_EQ(row.at(2, 1).x, 10);
    EXPECT_EQ(row.at(3, 1).x, 255);  // the gap
    EXPECT_EQ(row.at(4, 4).x, 20);
    EXPECT_EQ(row.at(0, 3).x, 255);  // below the shorter image
    EXPECT_EQ(side_by_side({}).width, 0);
}

TEST(SoftwareRenderer, ImageGridFillsRowsThenColumns) {
    std::vector<Image> images;
    for (int i = 0; i < 5; ++i)
        images.push_back(solid(2, 3, std::uint8_t(10 * (i + 1))));
    const Image sheet = image_grid(images, 3, 2);
    EXPECT_EQ(sheet.width, 3 * 2 + 2 * 2);
    EXPECT_EQ(sheet.height, 2 * 3 + 2);
    EXPECT_EQ(sheet.at(0, 0).x, 10);
    EXPECT_EQ(sheet.at(4, 0).x, 20);
    EXPECT_EQ(sheet.at(8, 2).x, 30);
    EXPECT_EQ(sheet.at(0, 5).x, 40);
    EXPECT_EQ(sheet.at(4, 7).x, 50);
    EXPECT_EQ(sheet.at(8, 7).x, 255);  // no sixth image
    EXPECT_EQ(sheet.at(2, 0).x, 255);  // gap
}

}  // namespace
}  // namespace treecage
