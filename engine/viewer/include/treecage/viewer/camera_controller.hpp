#pragma once
// The viewer's input, without GL or GLFW: an orbit camera and a controller that turns window
// events (cursor positions in window pixels, buttons, wheel notches, keys) into camera moves,
// cage-vertex picks and drags. The GLFW callbacks of the viewer feed it event by event, so a
// quick press-move-release between two frames is not lost; the tests feed it synthetic events.
// Picking and dragging project with view_projection_matrix(), the matrix TreeRenderer draws
// with, so what is under the cursor on screen is what gets picked.
//
// Conventions: window pixels, x right, y down, (0, 0) the window's top-left corner, a pixel
// (x, y) covering [x, x+1) × [y, y+1) (GLFW's cursor coordinates). Angles in radians.

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include <glm/mat4x4.hpp>
#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include "treecage/deform/cage_rig.hpp"
#include "treecage/engine/software_renderer.hpp"

namespace treecage {

/// The GL view-projection of `camera` for a picture of aspect `aspect` (width / height):
/// glm::perspective(fov, aspect, near, far) · glm::lookAt(eye, target, up), near and far from the
/// eye's distance and the scene's radius [m] (they bound depth only; x and y on screen do not
/// depend on them). The same pinhole as the software renderer's project_to_pixel().
glm::mat4 view_projection_matrix(const Camera& camera, float aspect, float scene_radius);

/// Where `point` lands in a `viewport` (width, height) window through `matrix`, in window
/// pixels; empty behind the eye or for a non-finite point.
std::optional<glm::vec2> project_to_window(const glm::mat4& matrix, glm::vec2 viewport,
                                           glm::vec3 point);

/// The point where the ray through window position `cursor` meets the plane through
/// `plane_point` with normal `plane_normal`; empty when the ray is parallel to it or the plane
/// is behind the eye. `inverse_matrix` is the inverse of the view-projection.
std::optional<glm::vec3> cursor_on_plane(const glm::mat4& inverse_matrix, glm::vec2 viewport,
                                         glm::vec2 cursor, glm::vec3 plane_point,
                                         glm::vec3 plane_normal);

/// Orbit camera: yaw about +Y, pitch above the horizon, distance from the target.
struct OrbitCamera {
    glm::vec3 target{0.0f, 2.0f, 0.0f};
    float yaw = 0.4363323f;     ///< [rad], 25°
    float pitch = 0.1396263f;   ///< [rad], 8°
    float distance = 10.0f;     ///< [m]
    float fov_degrees = 30.0f;  ///< vertical

    /// The pinhole camera this orbit describes (up +Y, near 0.01 m).
    Camera camera() const;
    /// Frames `points` (e.g. the mesh positions) like frame_points() at 25° yaw and 8° pitch.
    void frame(std::span<const glm::vec3> points, float aspect);
};

/// Sensitivities and limits of the controller.
struct InputSettings {
    float orbit_radians_per_pixel = 0.008f;  ///< yaw and pitch per pixel of a left drag
    float min_pitch = -1.3962634f;           ///< [rad], −80°
    float max_pitch = 1.4835298f;            ///< [rad], 85°
    float zoom_per_notch = 0.9f;             ///< distance × this per wheel notch up (in), ÷ down
    float min_distance = 0.05f;              ///< [m]
    float max_distance = 1e4f;               ///< [m]
    float pick_radius_pixels = 14.0f;        ///< a cage vertex is picked within this of the cursor
};

/// A rectangle of the UI (the ImGui panel) in window pixels.
struct WindowRect {
    float x = 0.0f, y = 0.0f, width = 0.0f, height = 0.0f;
    bool contains(glm::vec2 p) const {
        return p.x >= x && p.y >= y && p.x < x + width && p.y < y + height;
    }
};

enum class MouseButton { left, right, middle };
enum class Key { space, escape };

/// The cage vertices a press picked: one vertex, or in ring mode the ring it belongs to.
struct CageSelection {
    std::int32_t cage = -1;               ///< index into CageRig::cages; −1 = nothing picked
    std::vector<std::uint32_t> vertices;  ///< the cage's own vertex indices
};

/// Turns window events into camera moves, picks and drags. Allocates only when a pick selects
/// (the selection's vertex list) and when a new drag starts.
class CameraController {
public:
    explicit CameraController(InputSettings settings = {});

    // State the viewer sets before handing over a frame's events.
    /// Window size in pixels (≥ 1 each; smaller values are taken as 1).
    void set_viewport(int width, int height);
    /// Scene radius [m] for the projection's depth range (as TreeRenderer's bounds radius).
    void set_scene_radius(float radius) { scene_radius_ = radius; }
    /// The cages to pick from: the rig and this frame's vertex positions (#K×3, the rig's flat
    /// layout); cages of level ≥ max_levels are not picked. Null rig = nothing to pick. The spans
    /// must stay valid until the next call.
    void set_cages(const CageRig* rig, std::span<const float> cage_positions, int max_levels);
    /// Edit mode: a left press on a cage vertex picks and drags it instead of orbiting. Ring
    /// mode: the pick takes the whole ring the vertex belongs to.
    void set_edit_mode(bool edit, bool ring);
    /// The UI's claim on input: `wants_mouse` (a widget is held, a popup is open) blocks every
    /// press and wheel notch; presses and notches inside one of `windows` are blocked too;
    /// `wants_keyboard` (text entry) blocks keys. The span must stay valid until the next call.
    void set_ui_capture(bool wants_mouse, bool wants_keyboard, std::span<const WindowRect> windows);

    // Events, in the order they happened.
    void cursor_moved(double x, double y);
    void button(MouseButton button, bool pressed, bool shift);
    /// Wheel: `notches` > 0 is up (zoom in).
    void scrolled(double notches);
    void key(Key key, bool pressed);

    // Results.
    OrbitCamera& orbit() { return orbit_; }
    const OrbitCamera& orbit() const { return orbit_; }
    Camera camera() const { return orbit_.camera(); }
    /// The matrix picking uses: view_projection_matrix(camera(), aspect, scene radius).
    glm::mat4 matrix() const;
    const CageSelection& selection() const { return selection_; }
    void clear_selection();
    bool dragging_vertex() const { return mode_ == Mode::drag_vertex; }
    bool orbiting() const { return mode_ == Mode::orbit; }
    bool panning() const { return mode_ == Mode::pan; }
    /// The drag of the selection since the last call [m, world frame], zero when none; the
    /// viewer adds it to the cage edits. The total since the press keeps the grabbed vertex in
    /// the plane through it facing the camera, under the cursor.
    glm::vec3 take_drag_delta();
    /// Space presses since the last call (play / pause toggles), and whether Escape was pressed.
    int take_play_toggles();
    bool quit_requested() const { return quit_; }

private:
    enum class Mode { idle, blocked, orbit, pan, drag_vertex };
    bool ui_blocks(glm::vec2 at) const;
    bool pick(glm::vec2 cursor);
    glm::vec3 cage_vertex(std::size_t flat_index) const;

    InputSettings settings_;
    OrbitCamera orbit_;
    glm::vec2 viewport_{1.0f, 1.0f};
    float scene_radius_ = 1.0f;
    const CageRig* rig_ = nullptr;
    std::span<const float> cage_positions_;
    int max_levels_ = 1 << 20;
    bool edit_ = false, ring_ = false;
    bool ui_wants_mouse_ = false, ui_wants_keyboard_ = false;
    std::span<const WindowRect> ui_windows_;

    Mode mode_ = Mode::idle;
    MouseButton held_ = MouseButton::left;
    glm::vec2 cursor_{0.0f};
    bool cursor_known_ = false;
    CageSelection selection_;
    // Vertex drag: the plane (through the grabbed vertex, facing the camera), the cursor's
    // point on it at the press, the drag so far and how much of it was taken.
    glm::vec3 plane_point_{0.0f}, plane_normal_{0.0f}, grab_{0.0f};
    glm::vec3 dragged_{0.0f}, taken_{0.0f};
    int play_toggles_ = 0;
    bool quit_ = false;
};

}  // namespace treecage
