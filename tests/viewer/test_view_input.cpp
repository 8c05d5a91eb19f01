// The windowed viewer driven through the real X input path: `treecage view` in a visible window
// (not --headless) on the display (Xvfb in CI), X events from XTest through `xdotool`: a click
// on a panel checkbox, a cage-vertex drag, an orbit drag, wheel notches on the tree and on the
// panel, a click on a panel button, Escape. The viewer reports its state (camera, widget
// rectangles, edits) after its first frames and at exit; what the events did is checked against
// the rig and camera computed here, with the software renderer's projection.
//
// One test: it owns the pointer of the display while it runs (ctest runs tests in parallel, and
// only this one drives input). Skipped without a display or xdotool, unless
// TREECAGE_REQUIRE_DISPLAY is set (CI), when it fails.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "gl_test_context.hpp"
#include "test_support.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/software_renderer.hpp"
#include "treecage/viewer/animated_tree.hpp"
#include "treecage/viewer/camera_controller.hpp"

namespace treecage {
namespace {

const std::string cli = TREECAGE_CLI;
constexpr int width = 800;
constexpr int height = 600;

bool wait_for_file(const std::string& path, double seconds) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < until) {
        if (std::filesystem::exists(path)) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return std::filesystem::exists(path);
}

nlohmann::json read_json(const std::string& path) {
    std::ifstream in(path);
    std::stringstream text;
    text << in.rdbuf();
    return nlohmann::json::parse(text.str(), nullptr, false);
}

std::string read_text(const std::string& path) {
    std::ifstream in(path);
    std::stringstream text;
    text << in.rdbuf();
    return text.str();
}

glm::vec3 vec3_of(const nlohmann::json& j) {
    return {j.at(0).get<float>(), j.at(1).get<float>(), j.at(2).get<float>()};
}

WindowRect rect_of(const nlohmann::json& j) {
    return {j.at(0).get<float>(), j.at(1).get<float>(), j.at(2).get<float>(), j.at(3).get<float>()};
}

// xdotool on the display; positions are window pixels plus the window's origin.
struct Pointer {
    int origin_x = 0, origin_y = 0;
    std::string script;
    Pointer& move(glm::vec2 p) {
        script += " mousemove " + std::to_string(origin_x + static_cast<int>(std::lround(p.x))) +
                  " " + std::to_string(origin_y + static_cast<int>(std::lround(p.y)));
        return *this;
    }
    Pointer& sleep(double seconds) {
        script += " sleep " + std::to_string(seconds);
        return *this;
    }
    Pointer& raw(const std::string& command) {
        script += " " + command;
        return *this;
    }
    // Press, move to `to` in steps, release.
    Pointer& drag(glm::vec2 from, glm::vec2 to, int steps) {
        move(from).sleep(0.2).raw("mousedown 1").sleep(0.1);
        for (int s = 1; s <= steps; ++s)
            move(from + (to - from) * (static_cast<float>(s) / static_cast<float>(steps)))
                .sleep(0.05);
        return sleep(0.1).raw("mouseup 1").sleep(0.2);
    }
    Pointer& click(glm::vec2 at, int button = 1) {
        // ImGui acts on a click over the next two frames: give a loaded machine time for them.
        return move(at).sleep(0.25).raw("click " + std::to_string(button)).sleep(0.7);
    }
};

TEST(ViewInput, RealPointerAndKeyEventsEditOrbitZoomAndPressButtons) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    if (std::system("command -v xdotool >/dev/null 2>&1") != 0) {
        if (test::display_required())
            FAIL() << "TREECAGE_REQUIRE_DISPLAY is set but xdotool is missing (apt-get install "
                      "xdotool)";
        GTEST_SKIP() << "no xdotool on the PATH (Debian: apt-get install xdotool); the real "
                        "input test is skipped";
    }
    test::ScratchDir dir("view_input");
    const std::string ready = dir.file("ready.json"), state = dir.file("state.json");
    const std::string edits = dir.file("edits.json"), log = dir.file("log.txt");
    const std::string rc = dir.file("rc.txt");
    // In the background, with a frame cap and a time limit so that nothing hangs.
    const std::string view = "timeout 120 " + cli +
                             " view apple --detail 0.4 --wind calm --paused --width " +
                             std::to_string(width) + " --height " + std::to_string(height) +
                             " --frames 20000 --ready-file " + ready + " --state-out " + state +
                             " --save-edits-on-exit " + edits;
    ASSERT_EQ(std::system(("(" + view + " >" + log + " 2>&1; echo $? >" + rc + ") &").c_str()), 0);
    ASSERT_TRUE(wait_for_file(ready, 60.0)) << read_text(log);
    const nlohmann::json before = read_json(ready);
    ASSERT_FALSE(before.is_discarded()) << read_text(ready);
    ASSERT_EQ(before["window"]["width"].get<int>(), width);
    ASSERT_EQ(before["window"]["height"].get<int>(), height);
    EXPECT_FALSE(before["edit_mode"].get<bool>());
    EXPECT_FALSE(before["playing"].get<bool>());

    // The same tree and rig as the viewer's (preset, seed 1, detail 0.4, depth 3, calm, t = 0:
    // the cages at rest), and the camera it reported.
    Result<TreeParameters> parameters = preset_parameters("apple");
    ASSERT_TRUE(parameters.ok());
    GenerateOptions generate;
    generate.detail = 0.4f;
    Result<TreeModel> model = generate_tree(*parameters, generate);
    ASSERT_TRUE(model.ok()) << model.error().message;
    TimelineSettings settings;
    settings.wind = WindSettings::calm();
    Result<AnimatedTree> tree = AnimatedTree::create(std::move(model).value(), settings);
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    const CageRig& rig = tree->timeline().rig();
    Camera camera;
    camera.eye = vec3_of(before["camera"]["eye"]);
    camera.target = vec3_of(before["camera"]["target"]);
    camera.vertical_fov_degrees = before["camera"]["fov_degrees"].get<float>();
    const auto pixel_of = [&](glm::vec3 p) {
        return project_to_pixel(camera, width, height, p).value_or(glm::vec2(-1e6f));
    };
    std::vector<glm::vec2> pixels;
    const std::span<const float> cages = tree->cage_positions();
    for (std::size_t i = 0; 3 * i < cages.size(); ++i)
        pixels.push_back(pixel_of({cages[3 * i], cages[3 * i + 1], cages[3 * i + 2]}));
    const WindowRect panel = rect_of(before["panel"]);
    const auto clear_of_panel = [&](glm::vec2 p) {
        return p.x > panel.x + panel.width + 20.0f || p.y > panel.y + panel.height + 20.0f;
    };
    const auto inside = [&](glm::vec2 p, float margin) {
        return p.x > margin && p.y > margin && p.x < width - margin && p.y < height - margin;
    };
    const auto nearest_vertex = [&](glm::vec2 p, std::size_t skip) {
        float nearest = std::numeric_limits<float>::infinity();
        for (std::size_t i = 0; i < pixels.size(); ++i)
            if (i != skip) nearest = std::min(nearest, glm::length(pixels[i] - p));
        return nearest;
    };

    // A limb cage vertex alone on screen (no other within 20 px), with room for the drag.
    const glm::vec2 drag_by(40.0f, -30.0f);
    std::size_t chosen_cage = 0, chosen_flat = 0;
    std::uint32_t chosen_k = 0;
    bool found = false;
    for (std::size_t c = 1; c < rig.cages.size() && !found; ++c)
        for (std::uint32_t k = 0; k < rig.cages[c].vertex_count && !found; ++k) {
            const std::size_t i = rig.vertex_index(c, k);
            const glm::vec2 p = pixels[i];
            if (inside(p, 40.0f) && inside(p + drag_by, 40.0f) && clear_of_panel(p) &&
                clear_of_panel(p + drag_by) && nearest_vertex(p, i) > 20.0f) {
                chosen_cage = c;
                chosen_k = k;
                chosen_flat = i;
                found = true;
            }
        }
    ASSERT_TRUE(found) << "no lone limb cage vertex on screen";
    // An empty spot for the orbit and the wheel: no cage vertex within 40 px, room to the right.
    glm::vec2 empty(-1.0f);
    for (int y = 40; y < height - 40 && empty.x < 0; y += 10)
        for (int x = width - 200; x > 0 && empty.x < 0; x -= 10) {
            const glm::vec2 p(x, y);
            if (clear_of_panel(p) && nearest_vertex(p, pixels.size()) > 40.0f &&
                glm::length(p - (pixels[chosen_flat] + drag_by)) > 40.0f &&
                inside(p + glm::vec2(100.0f, 0.0f), 20.0f))
                empty = p;
        }
    ASSERT_GE(empty.x, 0.0f);
    const auto centre = [&](const char* widget) {
        const WindowRect r = rect_of(before["widgets"][widget]);
        return glm::vec2(r.x + 0.5f * std::min(r.height, r.width), r.y + 0.5f * r.height);
    };

    Pointer pointer;
    pointer.origin_x = before["window"]["x"].get<int>();
    pointer.origin_y = before["window"]["y"].get<int>();
    pointer
        .click(centre("drag cage vertices"))                          // edit mode on
        .drag(pixels[chosen_flat], pixels[chosen_flat] + drag_by, 4)  // the cage vertex
        .drag(empty, empty + glm::vec2(100.0f, 0.0f), 5)              // nothing there: orbit
        .move(empty)
        .sleep(0.15)
        .raw("click 5 sleep 0.1 click 5 sleep 0.1 click 5")  // three notches down: zoom out
        .sleep(0.15)
        .move(glm::vec2(panel.x + 0.5f * panel.width, panel.y + 0.5f * panel.height))
        .sleep(0.15)
        .raw("click 4 sleep 0.1 click 4")  // on the panel: no zoom
        .sleep(0.15)
        .click(centre("play"))  // the Play button
        .move(empty)
        .sleep(0.15)
        .raw("key Escape");
    const int driven = std::system(("xdotool" + pointer.script).c_str());
    ASSERT_EQ(driven, 0) << "xdotool failed:" << pointer.script;
    ASSERT_TRUE(wait_for_file(rc, 60.0)) << "the viewer did not quit on Escape";
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    EXPECT_EQ(read_text(rc), "0\n") << read_text(log);
    const nlohmann::json after = read_json(state);
    ASSERT_FALSE(after.is_discarded()) << read_text(log);

    // The panel's checkbox and button were pressed; the viewer quit on Escape, not on its cap.
    EXPECT_TRUE(after["edit_mode"].get<bool>());
    EXPECT_TRUE(after["playing"].get<bool>());
    EXPECT_LT(after["frames"].get<long>(), 20000);
    // The orbit: 100 px right = yaw − 100 × 0.008 rad, pitch unchanged; the zoom: 3 notches
    // down = distance ÷ 0.9³; the 2 notches on the panel did nothing.
    EXPECT_NEAR(after["camera"]["yaw"].get<double>(),
                before["camera"]["yaw"].get<double>() - 100.0 * 0.008, 1e-5);
    EXPECT_NEAR(after["camera"]["pitch"].get<double>(), before["camera"]["pitch"].get<double>(),
                1e-6);
    EXPECT_NEAR(after["camera"]["distance"].get<double>(),
                before["camera"]["distance"].get<double>() / (0.9 * 0.9 * 0.9), 1e-4);
    EXPECT_EQ(vec3_of(after["camera"]["target"]), vec3_of(before["camera"]["target"]));

    // The saved edit moved the vertex under the press, in the plane facing the camera, so that
    // it stayed under the cursor: 40 px right and 30 px up on screen.
    Result<std::vector<CageEdit>> saved = read_cage_edits(edits, rig, tree->model());
    ASSERT_TRUE(saved.ok()) << saved.error().message;
    ASSERT_EQ(saved->size(), 1u) << read_text(edits);
    const CageEdit& edit = saved->front();
    EXPECT_EQ(edit.cage, chosen_cage);
    EXPECT_EQ(edit.vertices, std::vector<std::uint32_t>{chosen_k});
    EXPECT_EQ(edit.kind, CageEdit::Kind::offset);
    const glm::vec3 p(cages[3 * chosen_flat], cages[3 * chosen_flat + 1],
                      cages[3 * chosen_flat + 2]);
    const glm::vec2 moved = pixel_of(p + edit.value) - pixel_of(p);
    EXPECT_NEAR(moved.x, drag_by.x, 0.05f);
    EXPECT_NEAR(moved.y, drag_by.y, 0.05f);
    const glm::vec3 forward = glm::normalize(camera.target - camera.eye);
    const glm::vec3 right = glm::normalize(glm::cross(forward, camera.up));
    const glm::vec3 up = glm::cross(right, forward);
    EXPECT_NEAR(glm::dot(edit.value, forward), 0.0f, 1e-4f * glm::length(edit.value));
    EXPECT_GT(glm::dot(edit.value, right), 0.0f);
    EXPECT_GT(glm::dot(edit.value, up), 0.0f);
    // The orbit's press on empty space let go of the picked vertex.
    EXPECT_EQ(after["selection"]["cage"].get<long>(), -1);
}

}  // namespace
}  // namespace treecage
