// Offscreen GL pictures of a tree: not blank, the tree where the camera says, and a wind clip
// whose frames differ in the crown and nowhere else.

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "gl_test_context.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/viewer/animated_tree.hpp"
#include "treecage/viewer/tree_renderer.hpp"

namespace treecage {
namespace {

constexpr int width = 320;
constexpr int height = 240;

TreeModel low_detail_tree(const char* preset) {
    Result<TreeParameters> parameters = preset_parameters(preset);
    EXPECT_TRUE(parameters.ok());
    GenerateOptions options;
    options.detail = 0.4f;
    Result<TreeModel> model = generate_tree(*parameters, options);
    EXPECT_TRUE(model.ok()) << (model ? "" : model.error().message);
    return std::move(model).value();
}

// Pixels where two pictures differ by more than `threshold` in any channel.
std::vector<bool> difference_mask(const Image& a, const Image& b, int threshold) {
    std::vector<bool> mask(static_cast<std::size_t>(a.width) * a.height, false);
    for (std::size_t p = 0; p < mask.size(); ++p)
        for (std::size_t c = 0; c < 3; ++c)
            if (std::abs(int{a.pixels[3 * p + c]} - int{b.pixels[3 * p + c]}) > threshold)
                mask[p] = true;
    return mask;
}

struct PixelBox {
    float min_x = std::numeric_limits<float>::infinity(), min_y = min_x;
    float max_x = -min_x, max_y = -min_x;
    std::size_t count = 0;
    void add(float x, float y) {
        min_x = std::min(min_x, x);
        max_x = std::max(max_x, x);
        min_y = std::min(min_y, y);
        max_y = std::max(max_y, y);
        ++count;
    }
};

PixelBox box_of(const std::vector<bool>& mask) {
    PixelBox box;
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
            if (mask[static_cast<std::size_t>(y) * width + x])
                box.add(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f);
    return box;
}

struct Fixture {
    DrawSettings settings;
    Image with_tree, without_tree;
};

// Renders the tree, and the same scene without it (sky and ground only).
Fixture render_pair(TreeRenderer& renderer, const TreeModel& model) {
    Fixture f;
    f.settings.width = width;
    f.settings.height = height;
    f.settings.camera = frame_points(model.mesh.positions, 25.0f, 8.0f,
                                     static_cast<float>(width) / static_cast<float>(height));
    f.settings.ground_height = mesh_bounds(model.mesh).min.y;
    Result<Image> with_tree = renderer.render_image(f.settings);
    EXPECT_TRUE(with_tree.ok()) << (with_tree ? "" : with_tree.error().message);
    DrawSettings empty = f.settings;
    empty.show_bark = false;
    empty.show_leaves = false;
    Result<Image> without_tree = renderer.render_image(empty);
    EXPECT_TRUE(without_tree.ok());
    f.with_tree = std::move(with_tree).value();
    f.without_tree = std::move(without_tree).value();
    return f;
}

TEST(Render, TreeIsVisibleWhereTheCameraProjectsIt) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    const TreeModel model = low_detail_tree("apple");
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    ASSERT_TRUE(renderer->set_tree(model.mesh, nullptr).ok());
    const Fixture f = render_pair(*renderer, model);
    ASSERT_EQ(f.with_tree.width, width);
    ASSERT_EQ(f.with_tree.height, height);

    // Not blank: the background alone has a sky gradient and a ground, and the tree covers a
    // good part of a picture framed on it.
    const std::vector<bool> tree = difference_mask(f.with_tree, f.without_tree, 6);
    const PixelBox covered = box_of(tree);
    EXPECT_GT(covered.count, static_cast<std::size_t>(0.08 * width * height));

    // Where the software renderer's projection puts the vertices is where the pixels are. No
    // pixel lies outside the projected vertices' box; every triangle that projects to at least
    // 4 square pixels lies inside the covered box, and its centroid's pixel is covered (a few
    // bark triangles may sit behind a cap-less tube end, hence 99%).
    PixelBox projected, large;
    std::size_t large_triangles = 0, centroids_covered = 0;
    const auto pixel_of = [&](glm::vec3 p) {
        const std::optional<glm::vec2> pixel =
            project_to_pixel(f.settings.camera, width, height, p);
        EXPECT_TRUE(pixel.has_value());
        return pixel.value_or(glm::vec2(-1.0f));
    };
    for (const glm::vec3& p : model.mesh.positions) {
        const glm::vec2 pixel = pixel_of(p);
        projected.add(pixel.x, pixel.y);
    }
    for (std::size_t t = 0; t < model.mesh.indices.size(); t += 3) {
        const glm::vec2 a = pixel_of(model.mesh.positions[model.mesh.indices[t]]);
        const glm::vec2 b = pixel_of(model.mesh.positions[model.mesh.indices[t + 1]]);
        const glm::vec2 c = pixel_of(model.mesh.positions[model.mesh.indices[t + 2]]);
        const float area = 0.5f * std::abs((b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y));
        if (area < 4.0f) continue;
        ++large_triangles;
        for (glm::vec2 corner : {a, b, c})
            large.add(corner.x, corner.y);
        const glm::vec2 centroid = (a + b + c) / 3.0f;
        const int x = static_cast<int>(centroid.x), y = static_cast<int>(centroid.y);
        if (x >= 0 && x < width && y >= 0 && y < height &&
            tree[static_cast<std::size_t>(y) * width + x])
            ++centroids_covered;
    }
    ASSERT_GT(large_triangles, 50u);
    EXPECT_GE(covered.min_x, projected.min_x - 1.5f);
    EXPECT_LE(covered.max_x, projected.max_x + 1.5f);
    EXPECT_GE(covered.min_y, projected.min_y - 1.5f);
    EXPECT_LE(covered.max_y, projected.max_y + 1.5f);
    EXPECT_LE(covered.min_x, large.min_x + 1.5f);
    EXPECT_GE(covered.max_x, large.max_x - 1.5f);
    EXPECT_LE(covered.min_y, large.min_y + 1.5f);
    EXPECT_GE(covered.max_y, large.max_y - 1.5f);
    EXPECT_GE(static_cast<double>(centroids_covered), 0.99 * static_cast<double>(large_triangles));
    // The tree's top and bottom land where the camera says: the picture framed on the tree
    // has its lowest vertex (the trunk's base) and its highest within 2 pixels of the pixels.
    EXPECT_NEAR(covered.max_y, projected.max_y, 2.0f);
    EXPECT_NEAR(covered.min_y, projected.min_y, 2.0f);

    // A known point of the trunk, a third of the way up its skeleton, is covered by the tree,
    // and so is its neighbourhood (the trunk is several pixels wide there).
    const glm::vec3 trunk_point = skeleton_point_at(model.branches[0].skeleton, 0.3f).position;
    const std::optional<glm::vec2> at =
        project_to_pixel(f.settings.camera, width, height, trunk_point);
    ASSERT_TRUE(at.has_value());
    const int cx = static_cast<int>(at->x), cy = static_cast<int>(at->y);
    int covered_near = 0;
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
            covered_near += tree[static_cast<std::size_t>(cy + dy) * width + (cx + dx)] ? 1 : 0;
    EXPECT_EQ(covered_near, 9);
    // Bark there: darker and redder than the leaves' green and the sky's blue.
    const auto colour = f.with_tree.at(cx, cy);
    EXPECT_GT(colour.r, colour.b);
}

TEST(Render, WindFramesDifferInTheCrown) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    TimelineSettings settings;
    settings.wind = WindSettings::strong();
    Result<AnimatedTree> tree = AnimatedTree::create(low_detail_tree("apple"), settings);
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    ASSERT_TRUE(renderer->set_tree(tree->model().mesh, &tree->timeline().binding()).ok());
    const Fixture f = render_pair(*renderer, tree->model());
    const std::vector<bool> rest_tree = difference_mask(f.with_tree, f.without_tree, 6);

    std::vector<Image> frames;
    for (double t : {2.0, 3.0}) {
        ASSERT_TRUE(tree->advance_to(t).ok());
        ASSERT_TRUE(renderer->set_controls(tree->controls()).ok());
        Result<Image> frame = renderer->render_image(f.settings);
        ASSERT_TRUE(frame.ok()) << frame.error().message;
        frames.push_back(std::move(frame).value());
    }
    const std::vector<bool> changed = difference_mask(frames[0], frames[1], 24);
    const PixelBox change = box_of(changed);
    // The frames differ, in a good number of pixels (the crown sways) ...
    EXPECT_GT(change.count, rest_tree.size() / 100);
    // ... and where they differ is the crown: above the first limb's junction (the trunk below
    // it moves by a fraction of a pixel), inside the tree's picture widened a little.
    float lowest_limb = std::numeric_limits<float>::infinity();
    for (std::size_t b = 1; b < tree->model().branches.size(); ++b)
        lowest_limb = std::min(lowest_limb, tree->model().branches[b].skeleton.front().position.y);
    const glm::vec3 base = tree->model().branches[0].skeleton.front().position;
    const std::optional<glm::vec2> limb_pixel =
        project_to_pixel(f.settings.camera, width, height, glm::vec3(base.x, lowest_limb, base.z));
    ASSERT_TRUE(limb_pixel.has_value());
    std::size_t in_crown = 0;
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
            if (changed[static_cast<std::size_t>(y) * width + x] &&
                static_cast<float>(y) < limb_pixel->y + 4.0f)
                ++in_crown;
    EXPECT_GT(static_cast<double>(in_crown), 0.97 * static_cast<double>(change.count));
    const PixelBox rest_box = box_of(rest_tree);
    EXPECT_GT(change.min_x, rest_box.min_x - 0.15f * width);
    EXPECT_LT(change.max_x, rest_box.max_x + 0.15f * width);
    EXPECT_GT(change.min_y, rest_box.min_y - 0.15f * height);
}

// Luminance of a pixel, 0–255.
float luminance(const Image& image, int x, int y) {
    const auto c = image.at(x, y);
    return 0.299f * static_cast<float>(c.r) + 0.587f * static_cast<float>(c.g) +
           0.114f * static_cast<float>(c.b);
}

// The largest step in luminance between neighbouring pixels along rows, inside the trunk's
// image (a run of tree pixels through the picture's centre column, 3 pixels in from its
// silhouette), over the middle rows.
float largest_step_across_the_trunk(const Image& picture, const std::vector<bool>& tree) {
    float largest = 0.0f;
    for (int y = height / 2 - 30; y <= height / 2 + 30; ++y) {
        const auto covered = [&](int x) { return tree[static_cast<std::size_t>(y) * width + x]; };
        int left = width / 2, right = width / 2;
        if (!covered(left)) continue;
        while (left > 0 && covered(left - 1))
            --left;
        while (right < width - 1 && covered(right + 1))
            ++right;
        for (int x = left + 3; x + 1 <= right - 3; ++x)
            largest = std::max(largest,
                               std::abs(luminance(picture, x + 1, y) - luminance(picture, x, y)));
    }
    return largest;
}

TEST(Render, SmoothShadingHasNoFacetSteps) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    TimelineSettings timeline;
    timeline.wind = WindSettings::strong();
    Result<AnimatedTree> tree = AnimatedTree::create(low_detail_tree("apple"), timeline);
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    ASSERT_TRUE(renderer->set_tree(tree->model().mesh, &tree->timeline().binding()).ok());
    // A deformed frame: GPU positions, the CPU deformer's normals.
    ASSERT_TRUE(tree->advance_to(2.0).ok());
    ASSERT_TRUE(renderer->set_controls(tree->controls()).ok());
    ASSERT_TRUE(renderer->set_normals(tree->cpu_normals()).ok());
    EXPECT_FALSE(renderer->set_normals(std::vector<float>(5, 0.0f)).ok());

    // Close up on the lower trunk, which fills the middle of the picture: its radius from the
    // deformed trunk vertices around a fifth of its height.
    const TreeModel& model = tree->model();
    const glm::vec3 axis = skeleton_point_at(model.branches[0].skeleton, 0.2f).position;
    const std::span<const float> deformed = tree->cpu_positions();
    glm::vec3 centre(0.0f);
    float radius = 0.0f;
    std::size_t count = 0;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        if (model.mesh.branch_ids[v] == 0 && std::abs(model.mesh.positions[v].y - axis.y) < 0.15f) {
            centre += glm::vec3(deformed[3 * v], deformed[3 * v + 1], deformed[3 * v + 2]);
            ++count;
        }
    ASSERT_GT(count, 4u);
    centre /= static_cast<float>(count);
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        if (model.mesh.branch_ids[v] == 0 && std::abs(model.mesh.positions[v].y - axis.y) < 0.15f)
            radius = std::max(radius, glm::length(glm::vec2(deformed[3 * v] - centre.x,
                                                            deformed[3 * v + 2] - centre.z)));
    DrawSettings settings;
    settings.width = width;
    settings.height = height;
    settings.show_leaves = false;
    settings.camera.target = centre;
    settings.camera.eye = centre + glm::vec3(0.35f, 0.1f, 1.0f) * (radius * 4.0f);
    settings.camera.vertical_fov_degrees = 30.0f;
    settings.ground_height = mesh_bounds(model.mesh).min.y;
    DrawSettings empty = settings;
    empty.show_bark = false;
    Result<Image> smooth = renderer->render_image(settings);
    settings.smooth_shading = false;
    Result<Image> flat = renderer->render_image(settings);
    Result<Image> background = renderer->render_image(empty);
    ASSERT_TRUE(smooth.ok() && flat.ok() && background.ok());
    const std::vector<bool> trunk = difference_mask(*smooth, *background, 6);
    EXPECT_EQ(trunk, difference_mask(*flat, *background, 6));  // the same silhouette

    // Flat facets step at every facet edge; smooth shading changes gradually across them.
    const float flat_step = largest_step_across_the_trunk(*flat, trunk);
    const float smooth_step = largest_step_across_the_trunk(*smooth, trunk);
    EXPECT_GT(flat_step, 6.0f);
    EXPECT_LT(smooth_step, 0.2f * flat_step) << "flat " << flat_step << ", smooth " << smooth_step;
    // Without normals for the frame (set_controls makes them stale) the picture is flat.
    ASSERT_TRUE(renderer->set_controls(tree->controls()).ok());
    settings.smooth_shading = true;
    Result<Image> stale = renderer->render_image(settings);
    ASSERT_TRUE(stale.ok());
    EXPECT_EQ(stale->pixels, flat->pixels);
}

TEST(Render, RejectsBadPictureSizes) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    DrawSettings settings;
    settings.width = 0;
    EXPECT_FALSE(renderer->render_image(settings).ok());
    settings.width = 64;
    settings.height = 100000;
    EXPECT_FALSE(renderer->render_image(settings).ok());
}

}  // namespace
}  // namespace treecage
