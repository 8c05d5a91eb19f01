// The viewer's input without a window: synthetic event sequences in window pixels through
// CameraController, against expectations computed independently (the software renderer's
// project_to_pixel, the orbit formula, the documented sensitivities).

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/viewer/camera_controller.hpp"

namespace treecage {
namespace {

constexpr int width = 800;
constexpr int height = 600;

CameraController make_controller() {
    CameraController controller;
    controller.set_viewport(width, height);
    controller.set_scene_radius(3.0f);
    OrbitCamera& orbit = controller.orbit();
    orbit.target = glm::vec3(0.0f, 1.5f, 0.0f);
    orbit.distance = 8.0f;
    return controller;
}

// Presses `button` at `from`, moves to `to` in `steps` events, releases.
void drag(CameraController& c, MouseButton button, glm::vec2 from, glm::vec2 to, int steps = 5,
          bool shift = false) {
    c.cursor_moved(from.x, from.y);
    c.button(button, true, shift);
    for (int s = 1; s <= steps; ++s) {
        const glm::vec2 p =
            from + (to - from) * (static_cast<float>(s) / static_cast<float>(steps));
        c.cursor_moved(p.x, p.y);
    }
    c.button(button, false, shift);
}

glm::vec2 pixel_of(const Camera& camera, glm::vec3 p) {
    const std::optional<glm::vec2> pixel = project_to_pixel(camera, width, height, p);
    EXPECT_TRUE(pixel.has_value());
    return pixel.value_or(glm::vec2(-1e9f));
}

TEST(CameraController, ProjectsLikeTheSoftwareRenderer) {
    const CameraController c = make_controller();
    const Camera camera = c.camera();
    for (int i = 0; i < 50; ++i) {
        const float t = static_cast<float>(i);
        const glm::vec3 p(std::sin(1.3f * t) * 2.0f, 0.1f * t, std::cos(0.7f * t) * 2.0f);
        const std::optional<glm::vec2> gl = project_to_window(c.matrix(), {width, height}, p);
        ASSERT_TRUE(gl.has_value());
        const glm::vec2 software = pixel_of(camera, p);
        EXPECT_NEAR(gl->x, software.x, 2e-3f) << i;
        EXPECT_NEAR(gl->y, software.y, 2e-3f) << i;
    }
    // Behind the eye: nothing.
    EXPECT_FALSE(project_to_window(c.matrix(), {width, height},
                                   camera.eye + 2.0f * (camera.eye - camera.target))
                     .has_value());
}

TEST(CameraController, HorizontalDragOrbitsByPixelsTimesSensitivity) {
    CameraController c = make_controller();
    const OrbitCamera before = c.orbit();
    drag(c, MouseButton::left, {400, 300}, {400 + 125, 300}, 7);
    EXPECT_NEAR(c.orbit().yaw, before.yaw - 125.0f * InputSettings{}.orbit_radians_per_pixel,
                1e-6f);
    EXPECT_EQ(c.orbit().pitch, before.pitch);
    EXPECT_EQ(c.orbit().distance, before.distance);
    EXPECT_EQ(c.orbit().target, before.target);
    // Vertical: pitch, clamped at 85°.
    drag(c, MouseButton::left, {400, 300}, {400, 340}, 3);
    EXPECT_NEAR(c.orbit().pitch, before.pitch + 40.0f * 0.008f, 1e-6f);
    drag(c, MouseButton::left, {400, 100}, {400, 590}, 3);
    EXPECT_NEAR(c.orbit().pitch, InputSettings{}.max_pitch, 1e-6f);
    // The orbit keeps the eye at its distance from the target.
    const Camera camera = c.camera();
    EXPECT_NEAR(glm::length(camera.eye - camera.target), before.distance, 1e-4f);
    // Moving without a button held changes nothing.
    const float yaw = c.orbit().yaw;
    c.cursor_moved(10, 10);
    c.cursor_moved(700, 500);
    EXPECT_EQ(c.orbit().yaw, yaw);
}

TEST(CameraController, PanKeepsThePointUnderTheCursor) {
    for (const bool shift_left : {false, true}) {
        CameraController c = make_controller();
        const Camera before = c.camera();
        const glm::vec3 forward = glm::normalize(before.target - before.eye);
        const glm::vec3 right = glm::normalize(glm::cross(forward, before.up));
        const glm::vec3 up = glm::cross(right, forward);
        // A point of the target's plane, off centre, under the press.
        const glm::vec3 point = before.target + 0.7f * right - 0.4f * up;
        const glm::vec2 from = pixel_of(before, point);
        const glm::vec2 to = from + glm::vec2(37.0f, -21.0f);
        drag(c, shift_left ? MouseButton::left : MouseButton::right, from, to, 4, shift_left);
        const Camera after = c.camera();
        const glm::vec2 now = pixel_of(after, point);
        EXPECT_NEAR(now.x, to.x, 0.01f);
        EXPECT_NEAR(now.y, to.y, 0.01f);
        // A translation along right and up by the un-projected distance: at the target's depth
        // one pixel is 2·d·tan(fov/2)/height metres.
        const glm::vec3 moved = after.target - before.target;
        EXPECT_NEAR(glm::dot(moved, forward), 0.0f, 1e-5f);
        const float metres_per_pixel =
            2.0f * 8.0f * std::tan(0.5f * 30.0f * 0.017453292f) / static_cast<float>(height);
        EXPECT_NEAR(glm::dot(moved, right), -37.0f * metres_per_pixel, 1e-4f);
        EXPECT_NEAR(glm::dot(moved, up), -21.0f * metres_per_pixel, 1e-4f);
        EXPECT_NEAR(glm::length((after.eye - after.target) - (before.eye - before.target)), 0.0f,
                    1e-5f);
    }
}

TEST(CameraController, WheelZoomScalesTheDistanceAndClamps) {
    CameraController c = make_controller();
    c.cursor_moved(400, 300);
    c.scrolled(3.0);
    EXPECT_NEAR(c.orbit().distance, 8.0f * 0.9f * 0.9f * 0.9f, 1e-5f);
    c.scrolled(-5.0);
    EXPECT_NEAR(c.orbit().distance, 8.0f / (0.9f * 0.9f), 1e-4f);
    c.scrolled(1000.0);
    EXPECT_EQ(c.orbit().distance, InputSettings{}.min_distance);
    c.scrolled(-1e6);
    EXPECT_EQ(c.orbit().distance, InputSettings{}.max_distance);
    c.scrolled(std::numeric_limits<double>::quiet_NaN());
    EXPECT_EQ(c.orbit().distance, InputSettings{}.max_distance);
}

// A rig of the small test tree with its rest cage vertices.
struct RigFixture {
    CageRig rig;
    std::vector<float> positions;   // #K×3, the rig's flat layout
    std::vector<glm::vec3> points;  // the same, as points
    explicit RigFixture(int depth = 2) {
        Result<CageRig> built = build_cage_rig(test::small_tree(), {depth, 1, 0.05f});
        EXPECT_TRUE(built.ok()) << (built ? "" : built.error().message);
        rig = std::move(built).value();
        positions.assign(rig.rest_vertices.begin(), rig.rest_vertices.end());
        for (std::size_t i = 0; i + 2 < positions.size(); i += 3)
            points.emplace_back(positions[i], positions[i + 1], positions[i + 2]);
    }
    glm::vec3 vertex(std::size_t cage, std::uint32_t k) const {
        return points[rig.vertex_index(cage, k)];
    }
};

// The cage vertex whose nearest other vertex is farthest away on screen (picked unambiguously).
std::pair<std::size_t, std::uint32_t> loneliest_vertex(const RigFixture& f, const Camera& camera) {
    std::pair<std::size_t, std::uint32_t> best{0, 0};
    float best_gap = -1.0f;
    for (std::size_t c = 0; c < f.rig.cages.size(); ++c)
        for (std::uint32_t k = 0; k < f.rig.cages[c].vertex_count; ++k) {
            const glm::vec2 p = pixel_of(camera, f.vertex(c, k));
            if (p.x < 20 || p.y < 20 || p.x > width - 20 || p.y > height - 20) continue;
            float gap = std::numeric_limits<float>::infinity();
            for (const glm::vec3& q : f.points) {
                const float d = glm::length(pixel_of(camera, q) - p);
                if (d > 0.0f) gap = std::min(gap, d);
            }
            if (gap > best_gap) {
                best_gap = gap;
                best = {c, k};
            }
        }
    EXPECT_GT(best_gap, 8.0f);
    return best;
}

CameraController editing_controller(const RigFixture& f) {
    CameraController c = make_controller();
    c.orbit().frame(test::small_tree().mesh.positions, static_cast<float>(width) / height);
    c.set_cages(&f.rig, f.positions, 16);
    c.set_edit_mode(true, false);
    return c;
}

TEST(CameraController, PickingTakesTheNearestCageVertexWithinTheRadius) {
    const RigFixture f;
    CameraController c = editing_controller(f);
    const Camera camera = c.camera();
    const auto [cage, k] = loneliest_vertex(f, camera);
    const glm::vec2 at = pixel_of(camera, f.vertex(cage, k));
    c.cursor_moved(at.x + 3.0f, at.y - 2.0f);
    c.button(MouseButton::left, true, false);
    EXPECT_TRUE(c.dragging_vertex());
    EXPECT_FALSE(c.orbiting());
    ASSERT_EQ(c.selection().cage, static_cast<std::int32_t>(cage));
    ASSERT_EQ(c.selection().vertices, std::vector<std::uint32_t>{k});
    c.button(MouseButton::left, false, false);

    // A spot farther than the radius from every vertex's projection: nothing picked, the press
    // orbits instead.
    glm::vec2 empty(-1.0f);
    for (int y = 10; y < height && empty.x < 0; y += 7)
        for (int x = 10; x < width && empty.x < 0; x += 7) {
            float nearest = std::numeric_limits<float>::infinity();
            for (const glm::vec3& q : f.points)
                nearest = std::min(nearest, glm::length(pixel_of(camera, q) - glm::vec2(x, y)));
            if (nearest > InputSettings{}.pick_radius_pixels + 1.0f &&
                nearest < InputSettings{}.pick_radius_pixels + 4.0f)
                empty = glm::vec2(x, y);
        }
    ASSERT_GE(empty.x, 0.0f);
    c.cursor_moved(empty.x, empty.y);
    c.button(MouseButton::left, true, false);
    EXPECT_EQ(c.selection().cage, -1);
    EXPECT_TRUE(c.orbiting());
    c.button(MouseButton::left, false, false);

    // Cages at or beyond the level limit are not picked.
    c.set_cages(&f.rig, f.positions, f.rig.cages[cage].level);
    c.cursor_moved(at.x, at.y);
    c.button(MouseButton::left, true, false);
    EXPECT_NE(c.selection().cage, static_cast<std::int32_t>(cage));
    c.button(MouseButton::left, false, false);
}

TEST(CameraController, RingPickTakesTheWholeRing) {
    const RigFixture f;
    CameraController c = editing_controller(f);
    c.set_edit_mode(true, true);
    const auto [cage, k] = loneliest_vertex(f, c.camera());
    const glm::vec2 at = pixel_of(c.camera(), f.vertex(cage, k));
    c.cursor_moved(at.x, at.y);
    c.button(MouseButton::left, true, false);
    ASSERT_EQ(c.selection().cage, static_cast<std::int32_t>(cage));
    const std::set<std::uint32_t> picked(c.selection().vertices.begin(),
                                         c.selection().vertices.end());
    EXPECT_EQ(c.selection().vertices.front(), k);  // the grabbed vertex first
    bool found = false;
    for (int slice = 0; slice <= f.rig.cages[cage].segments; ++slice) {
        const std::vector<std::uint32_t> ring =
            cage_ring_vertices(f.rig, static_cast<std::uint32_t>(cage), slice);
        if (std::find(ring.begin(), ring.end(), k) == ring.end()) continue;
        EXPECT_EQ(picked, std::set<std::uint32_t>(ring.begin(), ring.end()));
        EXPECT_EQ(ring.size(), 4u);
        found = true;
    }
    EXPECT_TRUE(found);
}

TEST(CameraController, DraggedVertexStaysUnderTheCursorInThePlaneFacingTheCamera) {
    const RigFixture f;
    CameraController c = editing_controller(f);
    const Camera camera = c.camera();
    const OrbitCamera orbit = c.orbit();
    const auto [cage, k] = loneliest_vertex(f, camera);
    const glm::vec3 p = f.vertex(cage, k);
    const glm::vec2 at = pixel_of(camera, p);
    const glm::vec2 press = at + glm::vec2(2.0f, 1.0f);
    c.cursor_moved(press.x, press.y);
    c.button(MouseButton::left, true, false);
    ASSERT_TRUE(c.dragging_vertex());
    glm::vec3 total(0.0f);
    for (int s = 1; s <= 6; ++s) {
        const glm::vec2 q = press + glm::vec2(40.0f, -30.0f) * (static_cast<float>(s) / 6.0f);
        c.cursor_moved(q.x, q.y);
        if (s % 2 == 0) total += c.take_drag_delta();  // the viewer takes it per frame
    }
    c.button(MouseButton::left, false, false);
    total += c.take_drag_delta();
    EXPECT_EQ(c.take_drag_delta(), glm::vec3(0.0f));
    // The vertex moved with the cursor, exactly, in the plane through it facing the camera.
    const glm::vec2 moved = pixel_of(camera, p + total);
    EXPECT_NEAR(moved.x - at.x, 40.0f, 0.02f);
    EXPECT_NEAR(moved.y - at.y, -30.0f, 0.02f);
    const glm::vec3 forward = glm::normalize(camera.target - camera.eye);
    EXPECT_NEAR(glm::dot(total, forward), 0.0f, 1e-4f * glm::length(total));
    EXPECT_GT(glm::length(total), 0.0f);
    // The camera did not move.
    EXPECT_EQ(c.orbit().yaw, orbit.yaw);
    EXPECT_EQ(c.orbit().pitch, orbit.pitch);
    EXPECT_EQ(c.orbit().target, orbit.target);
}

TEST(CameraController, TheUiWantingTheMouseBlocksCameraMoves) {
    CameraController c = make_controller();
    const OrbitCamera before = c.orbit();
    c.set_ui_capture(true, false, {});
    drag(c, MouseButton::left, {400, 300}, {500, 350});
    drag(c, MouseButton::right, {400, 300}, {500, 350});
    c.scrolled(2.0);
    EXPECT_EQ(c.orbit().yaw, before.yaw);
    EXPECT_EQ(c.orbit().pitch, before.pitch);
    EXPECT_EQ(c.orbit().target, before.target);
    EXPECT_EQ(c.orbit().distance, before.distance);

    // A press inside the panel's rectangle is the panel's, also when the drag leaves it; a press
    // outside it orbits.
    const std::vector<WindowRect> panel{{10.0f, 10.0f, 340.0f, 500.0f}};
    c.set_ui_capture(false, false, panel);
    drag(c, MouseButton::left, {100, 100}, {600, 100});
    c.cursor_moved(200, 200);
    c.scrolled(1.0);
    EXPECT_EQ(c.orbit().yaw, before.yaw);
    EXPECT_EQ(c.orbit().distance, before.distance);
    drag(c, MouseButton::left, {500, 100}, {510, 100});
    EXPECT_NEAR(c.orbit().yaw, before.yaw - 10.0f * 0.008f, 1e-6f);

    // Keys: space toggles play, Escape asks to quit, unless text entry has the keyboard.
    c.set_ui_capture(false, true, panel);
    c.key(Key::space, true);
    c.key(Key::escape, true);
    EXPECT_EQ(c.take_play_toggles(), 0);
    EXPECT_FALSE(c.quit_requested());
    c.set_ui_capture(false, false, panel);
    c.key(Key::space, true);
    c.key(Key::space, false);
    c.key(Key::space, true);
    EXPECT_EQ(c.take_play_toggles(), 2);
    EXPECT_EQ(c.take_play_toggles(), 0);
    c.key(Key::escape, true);
    EXPECT_TRUE(c.quit_requested());
}

TEST(CameraController, BadInputChangesNothingAndDoesNotCrash) {
    const RigFixture f;
    CameraController c = make_controller();
    c.set_viewport(0, -5);  // taken as 1 × 1
    c.set_viewport(width, height);
    // Cage positions of the wrong size: nothing to pick, presses orbit.
    c.set_cages(&f.rig, std::span<const float>(f.positions).first(3), 16);
    c.set_edit_mode(true, true);
    const OrbitCamera before = c.orbit();
    c.cursor_moved(std::nan(""), 5.0);
    c.cursor_moved(400, 300);
    c.button(MouseButton::left, true, false);
    EXPECT_EQ(c.selection().cage, -1);
    c.cursor_moved(std::numeric_limits<double>::infinity(), 300);
    c.cursor_moved(410, 300);
    c.button(MouseButton::left, false, false);
    EXPECT_NEAR(c.orbit().yaw, before.yaw - 10.0f * 0.008f, 1e-6f);
    // A release without a press, a second button while one is held.
    c.button(MouseButton::middle, false, false);
    c.button(MouseButton::left, true, false);
    c.button(MouseButton::right, true, false);
    c.cursor_moved(420, 300);
    c.button(MouseButton::right, false, false);
    EXPECT_TRUE(c.orbiting());
    c.button(MouseButton::left, false, false);
    EXPECT_FALSE(c.orbiting());
    // The rig going away in the middle of a drag ends the drag.
    c.set_cages(&f.rig, f.positions, 16);
    c.set_cages(nullptr, {}, 16);
    EXPECT_EQ(c.selection().cage, -1);
    EXPECT_EQ(c.take_drag_delta(), glm::vec3(0.0f));
}

}  // namespace
}  // namespace treecage
