#pragma once
// A small CPU offscreen renderer for trees: the preview picture of a job, before/after figures of
// deformations, contact sheets. No GPU, no window. Z-buffered triangles with supersampling, a sun
// with a shadow map, sky and ground light, a ground plane, and overlays (cage lines, markers).
// Output is deterministic: the same input gives the same bytes for any thread count.

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// An RGB8 picture: rows from top to bottom, 3 bytes per pixel (sRGB-encoded).
struct Image {
    int width = 0;
    int height = 0;
    std::vector<std::uint8_t> pixels;  ///< 3·width·height

    /// Colour of pixel (x, y), (0, 0) being the top-left corner. Precondition: inside the image.
    glm::vec<3, std::uint8_t> at(int x, int y) const;
};

/// A pinhole camera looking from `eye` toward `target`. `up` only needs to be not parallel to
/// the view direction; the picture's up is its part perpendicular to that direction.
struct Camera {
    glm::vec3 eye{0.0f, 2.0f, 10.0f};
    glm::vec3 target{0.0f, 2.0f, 0.0f};
    glm::vec3 up{0.0f, 1.0f, 0.0f};
    float vertical_fov_degrees = 30.0f;
    float near_distance = 0.01f;  ///< geometry closer to the eye than this (metres) is clipped
};

/// A camera orbiting the box `bounds` that shows all of it in a picture of `aspect` = width /
/// height, with a small margin, the box's projection centred. yaw turns about +Y: 0 puts the
/// camera on the +Z side looking toward −Z, 90 on the +X side. pitch is the elevation above the
/// horizontal: positive looks down on the box. Works for a flat or empty box (a point).
Camera frame_bounds(const Bounds& bounds, float yaw_degrees, float pitch_degrees, float aspect);

/// Like frame_bounds, but fits the points themselves (e.g. the mesh positions) rather than
/// their bounding box, which frames a rounded crown more tightly. Non-finite points are ignored.
Camera frame_points(std::span<const glm::vec3> points, float yaw_degrees, float pitch_degrees,
                    float aspect);

/// Where `point` lands in a width × height picture taken with `camera`, in pixel units: pixel
/// (x, y) covers [x, x+1) × [y, y+1), y down. Empty when the point is not in front of the near
/// plane or the camera is degenerate. The same projection render_tree uses.
std::optional<glm::vec2> project_to_pixel(const Camera& camera, int width, int height,
                                          glm::vec3 point);

/// Lines drawn over the picture, e.g. the edges of the cages; one colour per set.
struct LineSet {
    std::vector<glm::vec3> positions;
    std::vector<std::uint32_t> segments;  ///< pairs of indices into positions, one per line
    glm::vec3 colour{1.0f, 0.78f, 0.1f};  ///< sRGB in [0,1]
    float width_pixels = 1.5f;
    /// Opacity of the parts behind the tree or the ground: 1 = no depth test (the whole line
    /// shows), 0 = depth-tested (hidden parts are not drawn), in between = x-ray.
    float occluded_opacity = 1.0f;
};

/// What to draw and how. Colours are sRGB in [0,1], as picked in a colour chooser.
struct RenderOptions {
    int width = 1280;
    int height = 720;
    int supersampling = 2;  ///< samples per pixel along each axis, 1–4 (2 = 4 samples)
    int thread_count = 0;   ///< 0 = OpenMP's default; the picture does not depend on it

    glm::vec3 sky_top_colour{0.36f, 0.56f, 0.84f};      ///< straight up
    glm::vec3 sky_horizon_colour{0.84f, 0.89f, 0.94f};  ///< at the horizon, and far ground

    bool ground_plane = true;
    std::optional<float> ground_height;  ///< y of the ground; unset = the lowest drawn vertex
    glm::vec3 ground_colour{0.50f, 0.55f, 0.44f};

    glm::vec3 light_direction{-0.5f, 0.85f, 0.6f};  ///< toward the sun; need not be unit length
    bool shadows = true;                            ///< sun shadows on the tree and the ground
    int shadow_map_size = 0;  ///< texels per side, 64–8192; 0 = from the picture's size

    bool show_leaves = true;
    glm::vec3 bark_colour{0.40f, 0.31f, 0.24f};
    glm::vec3 leaf_colour{0.33f, 0.52f, 0.20f};
    /// Ignore mesh.normals and derive smooth normals from the positions: for deformed positions
    /// whose normals were not updated. Empty or wrongly sized mesh.normals are derived anyway.
    bool recompute_normals = false;

    std::vector<LineSet> line_sets;  ///< drawn in order, over the shaded picture
    std::vector<glm::vec3> markers;  ///< dots drawn on top of everything else
    glm::vec3 marker_colour{0.92f, 0.08f, 0.06f};
    float marker_radius_pixels = 4.0f;
    float markers_occluded_opacity = 1.0f;  ///< as LineSet::occluded_opacity
};

/// Renders `mesh` (its positions may be deformed ones) seen by `camera`. Triangles of
/// Material::bark are one-sided (counter-clockwise front faces), leaves two-sided. Triangles
/// with a non-finite corner are skipped; an empty mesh gives sky and ground. Errors: an image
/// size outside 1–16384, supersampling outside 1–4, a degenerate camera, indices out of range
/// or not a multiple of 3, materials of the wrong size, a bad shadow map size, line set or
/// marker setting (docs/rendering.md lists them). Safe to call from several threads at once.
Result<Image> render_tree(const Mesh& mesh, const RenderOptions& options, const Camera& camera);

/// Writes `image` as a PNG at `path`, atomically: the file appears whole or not at all.
/// Errors name the path: an empty image, a folder that does not exist, no permission.
Status write_png(const Image& image, const std::string& path);

/// The images next to each other, left to right, top-aligned, separated by `gap_pixels` of
/// white; shorter ones are padded with white below. No images gives an empty Image.
Image side_by_side(const std::vector<Image>& images, int gap_pixels = 0);

/// A contact sheet: the images in rows of `columns` (at least 1), left to right then top to
/// bottom, each in a cell as large as the largest image, `gap_pixels` of white between cells.
Image image_grid(const std::vector<Image>& images, int columns, int gap_pixels = 0);

}  // namespace treecage
