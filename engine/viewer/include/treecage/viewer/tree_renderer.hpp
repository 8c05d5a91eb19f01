#pragma once
// The tree on the GPU: its mesh in vertex buffers and its cage deformation done in the vertex
// shader, the way engines skin characters. Per frame the controls (#K×3 floats, the binding's
// flat cage-vertex layout) go to the GPU, and for smooth shading the frame's normals (#V×3);
// each vertex adds Σ W_vk · controls[k] to its rest position, W being the binding's folded
// weights (Binding::vertex_weights), which are uploaded once. docs/viewer.md has the buffer
// layout. Also draws the ground, the sky, overlay lines (cages, skeleton) and dots (collision
// contacts), on screen or into an offscreen image.
//
// Every member function needs the GL context it was created in to be current.

#include <cstddef>
#include <memory>
#include <span>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/binding.hpp"
#include "treecage/engine/software_renderer.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// What one picture shows and how. Colours are sRGB in [0,1].
struct DrawSettings {
    Camera camera;
    int width = 1280;  ///< framebuffer pixels
    int height = 720;
    bool show_bark = true;
    bool show_leaves = true;
    bool show_lines = true;   ///< the overlay lines set by set_lines()
    bool show_points = true;  ///< the overlay dots set by set_points()
    bool ground_plane = true;
    /// Smooth: per-vertex normals (set_normals) interpolated over the triangles; off, or when
    /// this frame has no normals, flat facets from the deformed surface itself.
    bool smooth_shading = true;
    float ground_height = 0.0f;                     ///< y of the ground [m]
    glm::vec3 light_direction{-0.5f, 0.85f, 0.6f};  ///< toward the sun; need not be unit
    glm::vec3 bark_colour{0.40f, 0.31f, 0.24f};
    glm::vec3 leaf_colour{0.33f, 0.52f, 0.20f};
    glm::vec3 ground_colour{0.50f, 0.55f, 0.44f};
    glm::vec3 sky_top_colour{0.36f, 0.56f, 0.84f};
    glm::vec3 sky_horizon_colour{0.84f, 0.89f, 0.94f};
    glm::vec3 point_colour{0.92f, 0.08f, 0.06f};
    float point_size_pixels = 9.0f;
};

/// GPU buffers and shaders for one tree. Move-only; destroy it while its context is current.
class TreeRenderer {
public:
    /// Compiles the shaders. Errors: a shader that does not compile or link (the driver's log).
    static Result<TreeRenderer> create();

    TreeRenderer(TreeRenderer&&) noexcept;
    TreeRenderer& operator=(TreeRenderer&&) noexcept;
    ~TreeRenderer();

    /// Uploads a mesh (its positions are the rest pose) and, if `binding` is not null, its
    /// folded weights for GPU deformation. The binding must have been built for this mesh.
    /// Starts at the rest pose. Errors: sizes that disagree, a mesh too large for the GPU's
    /// texture buffers (the message gives the limit).
    Status set_tree(const Mesh& mesh, const Binding* binding);

    /// GPU deformation: the vertex shader deforms the rest pose by these controls (#K×3).
    /// Errors: no binding was given, a wrong size. Allocates nothing.
    Status set_controls(std::span<const float> controls);
    /// CPU deformation (e.g. a growth frame): draws these positions (#V×3) as they are.
    /// Errors: a wrong size. Allocates nothing.
    Status set_positions(std::span<const float> positions);

    /// This frame's vertex normals (#V×3, unit; e.g. the CPU deformer's), for smooth shading.
    /// Give them after set_controls() / set_positions(), which make the previous normals stale
    /// (the frame is then drawn flat). set_tree() starts with the mesh's own normals, if it has
    /// them. Errors: a wrong size. Allocates nothing.
    Status set_normals(std::span<const float> normals);

    /// Overlay lines: positions holds 2 points per segment, colours one sRGB colour per point.
    void set_lines(std::span<const glm::vec3> positions, std::span<const glm::vec3> colours);
    /// Overlay dots (e.g. collision contacts), drawn on top of everything.
    void set_points(std::span<const glm::vec3> positions);

    /// Draws sky, ground, tree and overlays into the currently bound framebuffer, using the
    /// whole of width × height as the viewport. The projection is the software renderer's
    /// (project_to_pixel gives where a point lands); the matrix is view_projection_matrix()
    /// of camera_controller.hpp.
    void draw(const DrawSettings& settings) const;

    /// Draws into an offscreen 4× multisampled target and reads it back: rows top to bottom,
    /// RGB8. Errors: a size outside 1–8192, a framebuffer the driver rejects.
    Result<Image> render_image(const DrawSettings& settings);

    /// The positions the vertex shader computes for the current controls or positions (#V×3),
    /// read back through transform feedback: the GPU deformation, for checking against the CPU
    /// deformer. `positions` is resized to #V×3.
    Status read_back_positions(std::vector<float>& positions);

    std::size_t vertex_count() const;
    /// The radius of the tree's rest bounds [m] (the projection's depth range uses it).
    float scene_radius() const;
    /// True when the vertex shader deforms (set_controls() was the last update).
    bool gpu_deformation() const;

private:
    struct State;
    explicit TreeRenderer(std::unique_ptr<State> state);
    std::unique_ptr<State> state_;
};

}  // namespace treecage
