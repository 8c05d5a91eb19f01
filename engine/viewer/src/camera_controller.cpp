#include "treecage/viewer/camera_controller.hpp"

#include <algorithm>
#include <cmath>

#include <glm/ext/matrix_clip_space.hpp>
#include <glm/ext/matrix_transform.hpp>
#include <glm/geometric.hpp>
#include <glm/matrix.hpp>
#include <glm/vec4.hpp>

#include "treecage/engine/cage_edits.hpp"

namespace treecage {
namespace {

constexpr float radians_per_degree = 0.017453292519943295f;

bool finite(glm::vec3 v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

// Window pixel → normalised device coordinates (x right, y up).
glm::vec2 to_ndc(glm::vec2 viewport, glm::vec2 pixel) {
    return {2.0f * pixel.x / viewport.x - 1.0f, 1.0f - 2.0f * pixel.y / viewport.y};
}

glm::vec3 unproject(const glm::mat4& inverse, glm::vec2 ndc, float depth) {
    const glm::vec4 p = inverse * glm::vec4(ndc, depth, 1.0f);
    return glm::vec3(p) / p.w;
}

}  // namespace

glm::mat4 view_projection_matrix(const Camera& camera, float aspect, float scene_radius) {
    const float distance = std::max(glm::length(camera.target - camera.eye), 1e-6f);
    const float near_distance = std::max(camera.near_distance, 0.002f * distance);
    const float far_distance = 4.0f * distance + 40.0f * std::max(scene_radius, 0.0f);
    const glm::mat4 projection =
        glm::perspective(glm::radians(camera.vertical_fov_degrees), std::max(aspect, 1e-6f),
                         near_distance, std::max(far_distance, 2.0f * near_distance));
    return projection * glm::lookAt(camera.eye, camera.target, camera.up);
}

std::optional<glm::vec2> project_to_window(const glm::mat4& matrix, glm::vec2 viewport,
                                           glm::vec3 point) {
    if (!finite(point)) return std::nullopt;
    const glm::vec4 clip = matrix * glm::vec4(point, 1.0f);
    if (!(clip.w > 0.0f)) return std::nullopt;
    const glm::vec2 ndc = glm::vec2(clip) / clip.w;
    return glm::vec2(0.5f * (ndc.x + 1.0f) * viewport.x, 0.5f * (1.0f - ndc.y) * viewport.y);
}

std::optional<glm::vec3> cursor_on_plane(const glm::mat4& inverse_matrix, glm::vec2 viewport,
                                         glm::vec2 cursor, glm::vec3 plane_point,
                                         glm::vec3 plane_normal) {
    const glm::vec2 ndc = to_ndc(viewport, cursor);
    const glm::vec3 near_point = unproject(inverse_matrix, ndc, -1.0f);
    const glm::vec3 far_point = unproject(inverse_matrix, ndc, 1.0f);
    const glm::vec3 direction = far_point - near_point;
    const float along = glm::dot(direction, plane_normal);
    if (!(std::abs(along) > 1e-12f)) return std::nullopt;
    const float s = glm::dot(plane_point - near_point, plane_normal) / along;
    if (!(s >= 0.0f) || !std::isfinite(s)) return std::nullopt;
    return near_point + s * direction;
}

Camera OrbitCamera::camera() const {
    Camera c;
    c.target = target;
    c.eye = target + distance * glm::vec3(std::cos(pitch) * std::sin(yaw), std::sin(pitch),
                                          std::cos(pitch) * std::cos(yaw));
    c.vertical_fov_degrees = fov_degrees;
    c.near_distance = 0.01f;
    return c;
}

void OrbitCamera::frame(std::span<const glm::vec3> points, float aspect) {
    const Camera framed = frame_points(points, 25.0f, 8.0f, aspect);
    target = framed.target;
    distance = glm::length(framed.eye - framed.target);
    yaw = 25.0f * radians_per_degree;
    pitch = 8.0f * radians_per_degree;
    fov_degrees = framed.vertical_fov_degrees;
}

CameraController::CameraController(InputSettings settings) : settings_(settings) {}

void CameraController::set_viewport(int width, int height) {
    viewport_ =
        glm::vec2(static_cast<float>(std::max(width, 1)), static_cast<float>(std::max(height, 1)));
}

void CameraController::set_cages(const CageRig* rig, std::span<const float> cage_positions,
                                 int max_levels) {
    const bool usable = rig != nullptr && cage_positions.size() == 3 * rig->vertex_count();
    rig_ = usable ? rig : nullptr;
    cage_positions_ = usable ? cage_positions : std::span<const float>{};
    max_levels_ = max_levels;
    if (rig_ == nullptr) {
        if (mode_ == Mode::drag_vertex) mode_ = Mode::blocked;
        selection_ = {};
    }
}

void CameraController::set_edit_mode(bool edit, bool ring) {
    edit_ = edit;
    ring_ = ring;
}

void CameraController::set_ui_capture(bool wants_mouse, bool wants_keyboard,
                                      std::span<const WindowRect> windows) {
    ui_wants_mouse_ = wants_mouse;
    ui_wants_keyboard_ = wants_keyboard;
    ui_windows_ = windows;
}

glm::mat4 CameraController::matrix() const {
    return view_projection_matrix(orbit_.camera(), viewport_.x / viewport_.y, scene_radius_);
}

void CameraController::clear_selection() {
    selection_ = {};
    if (mode_ == Mode::drag_vertex) mode_ = Mode::blocked;
}

bool CameraController::ui_blocks(glm::vec2 at) const {
    if (ui_wants_mouse_) return true;
    return std::any_of(ui_windows_.begin(), ui_windows_.end(),
                       [&](const WindowRect& r) { return r.contains(at); });
}

glm::vec3 CameraController::cage_vertex(std::size_t i) const {
    return {cage_positions_[3 * i], cage_positions_[3 * i + 1], cage_positions_[3 * i + 2]};
}

bool CameraController::pick(glm::vec2 cursor) {
    selection_ = {};
    if (rig_ == nullptr) return false;
    const glm::mat4 m = matrix();
    const glm::vec3 eye = orbit_.camera().eye;
    float best = settings_.pick_radius_pixels;
    float best_depth = 0.0f;
    std::size_t best_flat = 0;
    for (std::size_t c = 0; c < rig_->cages.size(); ++c) {
        if (rig_->cages[c].level >= max_levels_) continue;
        for (std::uint32_t k = 0; k < rig_->cages[c].vertex_count; ++k) {
            const std::size_t i = rig_->vertex_index(c, k);
            const glm::vec3 p = cage_vertex(i);
            const std::optional<glm::vec2> pixel = project_to_window(m, viewport_, p);
            if (!pixel) continue;
            const float distance = glm::length(*pixel - cursor);
            const float depth = glm::length(p - eye);
            // The nearest on screen; of two at the same spot, the one in front.
            if (distance < best ||
                (distance == best && selection_.cage >= 0 && depth < best_depth)) {
                best = distance;
                best_depth = depth;
                best_flat = i;
                selection_.cage = static_cast<std::int32_t>(c);
                selection_.vertices.assign(1, k);
            }
        }
    }
    if (selection_.cage < 0) return false;
    const auto cage = static_cast<std::uint32_t>(selection_.cage);
    if (ring_) {
        for (int slice = 0; slice <= rig_->cages[cage].segments; ++slice) {
            std::vector<std::uint32_t> ring = cage_ring_vertices(*rig_, cage, slice);
            if (std::find(ring.begin(), ring.end(), selection_.vertices.front()) != ring.end()) {
                // The grabbed vertex first: the drag plane goes through it.
                std::iter_swap(ring.begin(),
                               std::find(ring.begin(), ring.end(), selection_.vertices.front()));
                selection_.vertices = std::move(ring);
                break;
            }
        }
    }
    // The drag plane: through the grabbed vertex, facing the camera.
    const Camera camera = orbit_.camera();
    plane_point_ = cage_vertex(best_flat);
    plane_normal_ = glm::normalize(camera.target - camera.eye);
    const std::optional<glm::vec3> grab =
        cursor_on_plane(glm::inverse(m), viewport_, cursor, plane_point_, plane_normal_);
    if (!grab) {
        selection_ = {};
        return false;
    }
    grab_ = *grab;
    dragged_ = taken_ = glm::vec3(0.0f);
    return true;
}

void CameraController::cursor_moved(double x, double y) {
    const glm::vec2 cursor(static_cast<float>(x), static_cast<float>(y));
    if (!std::isfinite(cursor.x) || !std::isfinite(cursor.y)) return;
    const glm::vec2 previous = cursor_known_ ? cursor_ : cursor;
    cursor_ = cursor;
    cursor_known_ = true;
    const glm::vec2 d = cursor - previous;
    switch (mode_) {
        case Mode::orbit:
            orbit_.yaw -= d.x * settings_.orbit_radians_per_pixel;
            orbit_.pitch = std::clamp(orbit_.pitch + d.y * settings_.orbit_radians_per_pixel,
                                      settings_.min_pitch, settings_.max_pitch);
            break;
        case Mode::pan: {
            // The point of the target's plane under the cursor stays under it: the camera moves
            // by the difference of the two cursor positions' points on that plane.
            const Camera camera = orbit_.camera();
            const glm::mat4 inverse = glm::inverse(matrix());
            const glm::vec3 normal = glm::normalize(camera.target - camera.eye);
            const std::optional<glm::vec3> from =
                cursor_on_plane(inverse, viewport_, previous, camera.target, normal);
            const std::optional<glm::vec3> to =
                cursor_on_plane(inverse, viewport_, cursor, camera.target, normal);
            if (from && to) orbit_.target += *from - *to;
            break;
        }
        case Mode::drag_vertex: {
            const std::optional<glm::vec3> at = cursor_on_plane(
                glm::inverse(matrix()), viewport_, cursor, plane_point_, plane_normal_);
            if (at) dragged_ = *at - grab_;
            break;
        }
        case Mode::idle:
        case Mode::blocked:
            break;
    }
}

void CameraController::button(MouseButton button, bool pressed, bool shift) {
    if (!pressed) {
        if (mode_ != Mode::idle && button == held_) mode_ = Mode::idle;
        return;
    }
    if (mode_ != Mode::idle) return;  // another button is held
    held_ = button;
    if (!cursor_known_ || ui_blocks(cursor_)) {
        mode_ = Mode::blocked;
        return;
    }
    if (button == MouseButton::left && !shift) {
        mode_ = edit_ && pick(cursor_) ? Mode::drag_vertex : Mode::orbit;
        return;
    }
    mode_ = Mode::pan;
}

void CameraController::scrolled(double notches) {
    if (!std::isfinite(notches) || notches == 0.0) return;
    if (cursor_known_ && ui_blocks(cursor_)) return;
    if (ui_wants_mouse_) return;
    orbit_.distance = std::clamp(
        orbit_.distance * std::pow(settings_.zoom_per_notch, static_cast<float>(notches)),
        settings_.min_distance, settings_.max_distance);
}

void CameraController::key(Key key, bool pressed) {
    if (!pressed || ui_wants_keyboard_) return;
    if (key == Key::space) ++play_toggles_;
    if (key == Key::escape) quit_ = true;
}

glm::vec3 CameraController::take_drag_delta() {
    const glm::vec3 delta = dragged_ - taken_;
    taken_ = dragged_;
    return delta;
}

int CameraController::take_play_toggles() {
    const int toggles = play_toggles_;
    play_toggles_ = 0;
    return toggles;
}

}  // namespace treecage
