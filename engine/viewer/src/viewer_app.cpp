// The interactive viewer. One loop: input (camera, cage picking), simulation to the frame's
// time, upload of the controls (GPU deformation), drawing, the ImGui panel. Every per-frame
// buffer (lines, points, projections) is a member vector that keeps its storage.

#include "treecage/viewer/viewer_app.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include <epoxy/gl.h>
// epoxy before GLFW: GLFW must not include the system GL header.
#include <GLFW/glfw3.h>
#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_opengl3.h>
#include <imgui.h>

#include "treecage/engine/atomic_file.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/engine/collisions.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/tree_io.hpp"
#include "treecage/viewer/animated_tree.hpp"
#include "treecage/viewer/gl_context.hpp"
#include "treecage/viewer/overlays.hpp"
#include "treecage/viewer/tree_renderer.hpp"

namespace treecage {
namespace {

constexpr float degrees = std::numbers::pi_v<float> / 180.0f;
constexpr double wind_clip_seconds = 60.0;  // range of the time slider for wind

Result<TreeModel> load_source(const std::string& source, std::uint32_t seed, float detail) {
    Result<TreeParameters> preset = preset_parameters(source);
    if (preset) {
        GenerateOptions options;
        options.seed = seed;
        options.detail = detail;
        return generate_tree(*preset, options);
    }
    if (!std::filesystem::exists(source) && source.find('.') == std::string::npos)
        return Error{"'" + source + "' is neither a file nor a preset (apple, birch)"};
    Result<ImportedTree> imported = load_tree(source);
    if (!imported) return imported.error();
    return std::move(imported).value().model;
}

// Orbit camera: yaw about +Y, pitch above the horizon, distance to the target.
struct OrbitCamera {
    glm::vec3 target{0.0f, 2.0f, 0.0f};
    float yaw = 25.0f * degrees;
    float pitch = 8.0f * degrees;
    float distance = 10.0f;
    float fov_degrees = 30.0f;

    Camera camera() const {
        Camera c;
        c.target = target;
        c.eye = target + distance * glm::vec3(std::cos(pitch) * std::sin(yaw), std::sin(pitch),
                                              std::cos(pitch) * std::cos(yaw));
        c.vertical_fov_degrees = fov_degrees;
        c.near_distance = 0.01f;
        return c;
    }
    void frame(const TreeModel& model, float aspect) {
        const Camera framed = frame_points(model.mesh.positions, 25.0f, 8.0f, aspect);
        target = framed.target;
        distance = glm::length(framed.eye - framed.target);
        yaw = 25.0f * degrees;
        pitch = 8.0f * degrees;
        fov_degrees = framed.vertical_fov_degrees;
    }
};

// The camera's right and up vectors and the world size of one pixel at `depth`.
struct ScreenFrame {
    glm::vec3 right, up, forward;
    float metres_per_pixel_per_depth;
};

ScreenFrame screen_frame(const Camera& camera, int framebuffer_height) {
    ScreenFrame f;
    f.forward = glm::normalize(camera.target - camera.eye);
    f.right = glm::normalize(glm::cross(f.forward, camera.up));
    f.up = glm::cross(f.right, f.forward);
    f.metres_per_pixel_per_depth = 2.0f * std::tan(0.5f * camera.vertical_fov_degrees * degrees) /
                                   static_cast<float>(std::max(framebuffer_height, 1));
    return f;
}

class Viewer {
public:
    Viewer(const ViewerOptions& options, GlContext& context, TreeRenderer renderer)
        : options_(options), context_(context), renderer_(std::move(renderer)) {
        settings_ = options.timeline;
        playing_ = options.play;
        show_cages_ = options.show_cages;
        show_contacts_ = options.show_contacts;
        std::snprintf(source_text_.data(), source_text_.size(), "%s", options.source.c_str());
        std::snprintf(edits_text_.data(), edits_text_.size(), "%s",
                      options.edits_path.empty() ? "edits.json" : options.edits_path.c_str());
        wind_ = settings_.wind;
    }

    Status load(const std::string& source) {
        Result<TreeModel> model = load_source(source, options_.seed, options_.detail);
        if (!model) return model.error();
        return adopt(std::move(model).value(), source);
    }

    Result<ViewerReport> run();
    /// Loads options.edits_path (if any) onto the first tree, then run().
    Result<ViewerReport> run_with_edits() {
        if (!options_.edits_path.empty() && tree_) {
            Result<std::vector<CageEdit>> edits =
                read_cage_edits(options_.edits_path, tree_->timeline().rig(), tree_->model());
            if (!edits) return edits.error();
            if (Status set = tree_->set_edits(std::move(edits).value()); !set) return set.error();
        }
        return run();
    }

private:
    Status adopt(TreeModel model, const std::string& source);
    Status rebuild_kind();
    void handle_input();
    void update_simulation(double frame_seconds);
    void update_overlays();
    void draw_panel();
    void pick(double x, double y);
    void set_message(const std::string& text, bool error) {
        message_ = text;
        message_is_error_ = error;
    }
    double clip_seconds() const {
        return settings_.kind == ClipKind::growth
                   ? static_cast<double>(settings_.growth.growth_seconds) + 2.0
                   : wind_clip_seconds;
    }

    ViewerOptions options_;
    GlContext& context_;
    TreeRenderer renderer_;
    TimelineSettings settings_;
    WindSettings wind_;
    std::optional<AnimatedTree> tree_;
    std::unique_ptr<CageWireframe> wireframe_;
    std::unique_ptr<SkeletonOverlay> skeleton_;
    std::unique_ptr<CollisionDetector> collisions_;
    FrameCollisions contacts_;
    std::string source_;
    OrbitCamera orbit_;
    DrawSettings draw_;

    double time_ = 0.0;
    float speed_ = 1.0f;
    bool playing_ = true;
    bool show_leaves_ = true;
    bool show_cages_ = false;
    int cage_levels_ = 3;
    bool show_skeleton_ = false;
    bool show_contacts_ = false;
    bool edit_mode_ = false;
    bool ring_mode_ = false;
    float w_ = 0.2f;
    float wind_direction_degrees_ = 0.0f;

    // Picking and dragging.
    std::int32_t picked_cage_ = -1;
    std::vector<std::uint32_t> picked_vertices_;
    bool dragging_ = false;
    bool orbiting_ = false;
    bool panning_ = false;
    double last_x_ = 0.0, last_y_ = 0.0;

    std::vector<glm::vec3> line_points_, line_colours_, contact_points_;
    std::array<char, 512> source_text_{};
    std::array<char, 512> edits_text_{};
    std::string message_;
    bool message_is_error_ = false;
    double fps_ = 0.0;

public:
    double scroll_ = 0.0;  // accumulated by the scroll callback
};

Status Viewer::adopt(TreeModel model, const std::string& source) {
    Result<AnimatedTree> tree = AnimatedTree::create(std::move(model), settings_);
    if (!tree) return tree.error();
    if (Status set = renderer_.set_tree(tree->model().mesh, &tree->timeline().binding()); !set)
        return set;
    tree_.emplace(std::move(tree).value());
    wireframe_ = std::make_unique<CageWireframe>(tree_->timeline().rig());
    skeleton_ = std::make_unique<SkeletonOverlay>(tree_->model());
    collisions_.reset();
    contacts_.contacts.clear();
    source_ = source;
    picked_cage_ = -1;
    picked_vertices_.clear();
    w_ = settings_.global_weight;
    int width = 0, height = 0;
    glfwGetFramebufferSize(context_.window(), &width, &height);
    orbit_.frame(tree_->model(),
                 static_cast<float>(std::max(width, 1)) / static_cast<float>(std::max(height, 1)));
    draw_.ground_height = mesh_bounds(tree_->model().mesh).min.y;
    time_ = 0.0;
    return tree_->advance_to(0.0);
}

Status Viewer::rebuild_kind() {
    TreeModel model = tree_->model();
    std::vector<CageEdit> edits = tree_->edits();
    const double time = time_;
    if (Status adopted = adopt(std::move(model), source_); !adopted) return adopted;
    if (settings_.kind == ClipKind::wind && !edits.empty())
        if (Status kept = tree_->set_edits(std::move(edits)); !kept) return kept;
    time_ = std::min(time, clip_seconds());
    return tree_->advance_to(time_);
}

void Viewer::pick(double x, double y) {
    picked_cage_ = -1;
    picked_vertices_.clear();
    int width = 0, height = 0;
    glfwGetFramebufferSize(context_.window(), &width, &height);
    int window_width = 0, window_height = 0;
    glfwGetWindowSize(context_.window(), &window_width, &window_height);
    const float scale_x = static_cast<float>(width) / static_cast<float>(std::max(window_width, 1));
    const float scale_y =
        static_cast<float>(height) / static_cast<float>(std::max(window_height, 1));
    const glm::vec2 cursor(static_cast<float>(x) * scale_x, static_cast<float>(y) * scale_y);
    const Camera camera = orbit_.camera();
    const CageRig& rig = tree_->timeline().rig();
    const std::span<const float> cages = tree_->cage_positions();
    float best = 14.0f * scale_x;  // pick radius [pixels]
    for (std::size_t c = 0; c < rig.cages.size(); ++c) {
        if (rig.cages[c].level >= cage_levels_) continue;
        for (std::uint32_t k = 0; k < rig.cages[c].vertex_count; ++k) {
            const std::size_t i = rig.vertex_index(c, k);
            const glm::vec3 p(cages[3 * i], cages[3 * i + 1], cages[3 * i + 2]);
            const std::optional<glm::vec2> pixel = project_to_pixel(camera, width, height, p);
            if (!pixel) continue;
            const float distance = glm::length(*pixel - cursor);
            if (distance < best) {
                best = distance;
                picked_cage_ = static_cast<std::int32_t>(c);
                picked_vertices_.assign(1, k);
            }
        }
    }
    if (picked_cage_ < 0 || !ring_mode_) return;
    const std::uint32_t cage = static_cast<std::uint32_t>(picked_cage_);
    for (int slice = 0; slice <= rig.cages[cage].segments; ++slice) {
        std::vector<std::uint32_t> ring = cage_ring_vertices(rig, cage, slice);
        if (std::find(ring.begin(), ring.end(), picked_vertices_.front()) != ring.end()) {
            picked_vertices_ = std::move(ring);
            return;
        }
    }
}

void Viewer::handle_input() {
    GLFWwindow* window = context_.window();
    double x = 0.0, y = 0.0;
    glfwGetCursorPos(window, &x, &y);
    const double dx = x - last_x_, dy = y - last_y_;
    last_x_ = x;
    last_y_ = y;
    const ImGuiIO& io = ImGui::GetIO();
    const bool left = glfwGetMouseButton(window, GLFW_MOUSE_BUTTON_LEFT) == GLFW_PRESS;
    const bool right = glfwGetMouseButton(window, GLFW_MOUSE_BUTTON_RIGHT) == GLFW_PRESS ||
                       glfwGetMouseButton(window, GLFW_MOUSE_BUTTON_MIDDLE) == GLFW_PRESS;
    const bool shift = glfwGetKey(window, GLFW_KEY_LEFT_SHIFT) == GLFW_PRESS ||
                       glfwGetKey(window, GLFW_KEY_RIGHT_SHIFT) == GLFW_PRESS;
    const bool idle = !dragging_ && !orbiting_ && !panning_;
    if (idle && !io.WantCaptureMouse && left) {
        if (edit_mode_ && tree_ && settings_.kind == ClipKind::wind) {
            pick(x, y);
            dragging_ = picked_cage_ >= 0;
        }
        if (!dragging_) (shift ? panning_ : orbiting_) = true;
    } else if (idle && !io.WantCaptureMouse && right) {
        panning_ = true;
    }
    if (!left && !right) dragging_ = orbiting_ = panning_ = false;

    int width = 0, height = 0, window_width = 0, window_height = 0;
    glfwGetFramebufferSize(window, &width, &height);
    glfwGetWindowSize(window, &window_width, &window_height);
    const float pixel_scale =
        static_cast<float>(height) / static_cast<float>(std::max(window_height, 1));
    const Camera camera = orbit_.camera();
    const ScreenFrame frame = screen_frame(camera, height);
    if (orbiting_) {
        orbit_.yaw -= static_cast<float>(dx) * 0.008f;
        orbit_.pitch = std::clamp(orbit_.pitch + static_cast<float>(dy) * 0.008f, -80.0f * degrees,
                                  85.0f * degrees);
    } else if (panning_) {
        const float metres = orbit_.distance * frame.metres_per_pixel_per_depth * pixel_scale;
        orbit_.target +=
            metres * (-static_cast<float>(dx) * frame.right + static_cast<float>(dy) * frame.up);
    } else if (dragging_ && (dx != 0.0 || dy != 0.0) && picked_cage_ >= 0) {
        // Move the picked vertices in the plane facing the camera through the first of them.
        const std::span<const float> cages = tree_->cage_positions();
        const std::size_t i = tree_->timeline().rig().vertex_index(
            static_cast<std::size_t>(picked_cage_), picked_vertices_.front());
        const glm::vec3 p(cages[3 * i], cages[3 * i + 1], cages[3 * i + 2]);
        const float depth = std::max(glm::dot(p - camera.eye, frame.forward), 1e-3f);
        const float metres = depth * frame.metres_per_pixel_per_depth * pixel_scale;
        const glm::vec3 delta =
            metres * (static_cast<float>(dx) * frame.right - static_cast<float>(dy) * frame.up);
        if (Status dragged =
                tree_->drag(static_cast<std::uint32_t>(picked_cage_), picked_vertices_, delta);
            !dragged)
            set_message(dragged.error().message, true);
    }
    if (scroll_ != 0.0 && !io.WantCaptureMouse)
        orbit_.distance =
            std::clamp(orbit_.distance * std::pow(0.9f, static_cast<float>(scroll_)), 0.05f, 1e4f);
    scroll_ = 0.0;
    if (!io.WantCaptureKeyboard && ImGui::IsKeyPressed(ImGui::GetKeyIndex(ImGuiKey_Space), false))
        playing_ = !playing_;
}

void Viewer::update_simulation(double frame_seconds) {
    if (!tree_) return;
    if (playing_) {
        time_ += static_cast<double>(speed_) * frame_seconds;
        if (time_ > clip_seconds()) time_ = settings_.kind == ClipKind::growth ? 0.0 : time_;
    }
    if (Status advanced = tree_->advance_to(time_); !advanced)
        set_message(advanced.error().message, true);
    Status uploaded = tree_->gpu_deformable() ? renderer_.set_controls(tree_->controls())
                                              : renderer_.set_positions(tree_->cpu_positions());
    if (!uploaded) set_message(uploaded.error().message, true);
}

void Viewer::update_overlays() {
    line_points_.clear();
    line_colours_.clear();
    contact_points_.clear();
    if (!tree_) return;
    if (show_cages_ || edit_mode_)
        wireframe_->append_lines(tree_->cage_positions(), cage_levels_ - 1, line_points_,
                                 line_colours_);
    if (show_skeleton_)
        skeleton_->append_lines(tree_->cpu_positions(), line_points_, line_colours_);
    renderer_.set_lines(line_points_, line_colours_);
    // Collision contacts (engine/include/treecage/engine/collisions.hpp): the detector runs on
    // the CPU deformer's positions, only while the toggle is on.
    if (show_contacts_) {
        if (!collisions_) {
            Result<CollisionDetector> detector = CollisionDetector::create(tree_->model());
            if (!detector) {
                set_message("collisions: " + detector.error().message, true);
                show_contacts_ = false;
            } else {
                collisions_ = std::make_unique<CollisionDetector>(std::move(detector).value());
            }
        }
        if (collisions_) {
            if (Status checked = collisions_->check(tree_->cpu_positions(), contacts_); !checked)
                set_message("collisions: " + checked.error().message, true);
            for (const BranchContact& contact : contacts_.contacts)
                contact_points_.push_back(contact.point);
        }
    }
    // The picked vertices, as dots.
    if (edit_mode_ && picked_cage_ >= 0) {
        const std::span<const float> cages = tree_->cage_positions();
        for (std::uint32_t k : picked_vertices_) {
            const std::size_t i =
                tree_->timeline().rig().vertex_index(static_cast<std::size_t>(picked_cage_), k);
            contact_points_.emplace_back(cages[3 * i], cages[3 * i + 1], cages[3 * i + 2]);
        }
    }
    renderer_.set_points(contact_points_);
}

void Viewer::draw_panel() {
    ImGui::SetNextWindowPos(ImVec2(10, 10), ImGuiCond_FirstUseEver);
    ImGui::SetNextWindowSize(ImVec2(340, 0), ImGuiCond_FirstUseEver);
    ImGui::Begin("treecage");
    ImGui::Text("%.0f frames/s  (%.2f ms)", fps_, fps_ > 0.0 ? 1000.0 / fps_ : 0.0);
    if (tree_)
        ImGui::Text("%s: %zu vertices, %zu cages", source_.c_str(),
                    tree_->model().mesh.vertex_count(), tree_->timeline().rig().cages.size());

    ImGui::InputText("tree", source_text_.data(), source_text_.size());
    ImGui::SameLine();
    if (ImGui::Button("Load")) {
        if (Status loaded = load(source_text_.data()); !loaded)
            set_message("cannot load: " + loaded.error().message, true);
        else
            set_message("loaded " + std::string(source_text_.data()), false);
    }

    if (ImGui::CollapsingHeader("Playback", ImGuiTreeNodeFlags_DefaultOpen)) {
        if (ImGui::Button(playing_ ? "Pause" : "Play")) playing_ = !playing_;
        ImGui::SameLine();
        ImGui::SliderFloat("speed", &speed_, 0.0f, 4.0f);
        float time = static_cast<float>(time_);
        const char* label = settings_.kind == ClipKind::growth ? "growth time [s]" : "time [s]";
        if (ImGui::SliderFloat(label, &time, 0.0f, static_cast<float>(clip_seconds())))
            time_ = static_cast<double>(time);
        bool growth = settings_.kind == ClipKind::growth;
        if (ImGui::Checkbox("growth clip (seedling to tree)", &growth) && tree_) {
            settings_.kind = growth ? ClipKind::growth : ClipKind::wind;
            if (Status rebuilt = rebuild_kind(); !rebuilt)
                set_message(rebuilt.error().message, true);
        }
        ImGui::SliderFloat("w", &w_, 0.0f, 1.0f);
        if (ImGui::IsItemDeactivatedAfterEdit() && tree_) {
            settings_.global_weight = w_;
            if (Status set = tree_->set_global_weight(w_); !set)
                set_message(set.error().message, true);
            else if (Status uploaded =
                         renderer_.set_tree(tree_->model().mesh, &tree_->timeline().binding());
                     !uploaded)
                set_message(uploaded.error().message, true);
        }
    }
    if (ImGui::CollapsingHeader("Wind", ImGuiTreeNodeFlags_DefaultOpen)) {
        bool changed = false;
        changed |= ImGui::SliderFloat("direction [deg]", &wind_direction_degrees_, -180.0f, 180.0f);
        changed |= ImGui::SliderFloat("speed [m/s]", &wind_.mean_speed, 0.0f, 30.0f);
        changed |= ImGui::SliderFloat("gust strength", &wind_.gusts.strength, 0.0f, 2.0f);
        changed |= ImGui::SliderFloat("gusts per s", &wind_.gusts.rate, 0.0f, 1.0f);
        changed |= ImGui::SliderFloat("turbulence", &wind_.turbulence.intensity, 0.0f, 1.0f);
        if (changed && tree_) {
            const float a = wind_direction_degrees_ * degrees;
            wind_.direction = glm::vec3(std::cos(a), 0.0f, std::sin(a));
            // Growth clips re-simulate on every change: apply those when the slider is let go.
            if (settings_.kind == ClipKind::wind)
                if (Status set = tree_->set_wind(wind_); !set)
                    set_message(set.error().message, true);
            settings_.wind = wind_;
        }
        if (ImGui::IsItemDeactivatedAfterEdit() && settings_.kind == ClipKind::growth && tree_)
            if (Status set = tree_->set_wind(wind_); !set) set_message(set.error().message, true);
    }
    if (ImGui::CollapsingHeader("Show", ImGuiTreeNodeFlags_DefaultOpen)) {
        ImGui::Checkbox("leaves", &show_leaves_);
        ImGui::SameLine();
        ImGui::Checkbox("skeleton", &show_skeleton_);
        ImGui::Checkbox("cages", &show_cages_);
        ImGui::SameLine();
        ImGui::SliderInt("levels", &cage_levels_, 1, 8);
        if (ImGui::Checkbox("collision contacts (red)", &show_contacts_) && !show_contacts_)
            contacts_.contacts.clear();
        if (show_contacts_) ImGui::Text("%zu contacts", contacts_.contacts.size());
    }
    if (ImGui::CollapsingHeader("Edit cages", ImGuiTreeNodeFlags_DefaultOpen)) {
        ImGui::Checkbox("drag cage vertices", &edit_mode_);
        ImGui::SameLine();
        ImGui::Checkbox("whole ring", &ring_mode_);
        if (tree_) {
            ImGui::Text("%zu edits", tree_->edits().size());
            ImGui::SameLine();
            if (ImGui::Button("Undo") && !tree_->edits().empty()) {
                std::vector<CageEdit> edits = tree_->edits();
                edits.pop_back();
                (void)tree_->set_edits(std::move(edits));
            }
            ImGui::SameLine();
            if (ImGui::Button("Clear")) (void)tree_->set_edits({});
            ImGui::InputText("file", edits_text_.data(), edits_text_.size());
            if (ImGui::Button("Save edits")) {
                const std::string path = edits_text_.data();
                const std::string json = cage_edits_json(tree_->edits());
                Status saved = write_file_atomically(path, [&](std::ostream& out) -> Status {
                    out << json;
                    return ok_status();
                });
                if (!saved)
                    set_message(saved.error().message, true);
                else
                    set_message("saved " + path + "; replay: treecage deform " + source_ +
                                    " --depth " + std::to_string(settings_.rig.depth) +
                                    " --segments " + std::to_string(settings_.rig.segments) +
                                    " --w " + std::to_string(settings_.global_weight) + " --edit " +
                                    path + " --out bent.glb",
                                false);
            }
            ImGui::SameLine();
            if (ImGui::Button("Load edits")) {
                Result<std::vector<CageEdit>> edits =
                    read_cage_edits(edits_text_.data(), tree_->timeline().rig(), tree_->model());
                if (!edits)
                    set_message(edits.error().message, true);
                else if (Status set = tree_->set_edits(std::move(edits).value()); !set)
                    set_message(set.error().message, true);
                else
                    set_message("loaded edits " + std::string(edits_text_.data()), false);
            }
        }
    }
    if (!message_.empty()) {
        ImGui::Separator();
        ImGui::PushStyleColor(ImGuiCol_Text, message_is_error_ ? ImVec4(1.0f, 0.45f, 0.4f, 1.0f)
                                                               : ImVec4(0.7f, 1.0f, 0.7f, 1.0f));
        ImGui::TextWrapped("%s", message_.c_str());
        ImGui::PopStyleColor();
    }
    ImGui::TextDisabled(
        "left drag: orbit (edit mode: drag a cage vertex)  right or shift drag: "
        "pan  wheel: zoom  space: play/pause");
    ImGui::End();
}

Result<ViewerReport> Viewer::run() {
    GLFWwindow* window = context_.window();
    ViewerReport report;
    report.gl = context_.description();
    const auto started = std::chrono::steady_clock::now();
    auto last = started;
    double fps_window_seconds = 0.0;
    int fps_window_frames = 0;
    while (!glfwWindowShouldClose(window) &&
           (options_.max_frames < 0 || report.frames < options_.max_frames)) {
        glfwPollEvents();
        const auto now = std::chrono::steady_clock::now();
        const double wall = std::chrono::duration<double>(now - last).count();
        last = now;
        fps_window_seconds += wall;
        if (++fps_window_frames >= 20 || fps_window_seconds > 0.5) {
            fps_ = fps_window_seconds > 0.0 ? fps_window_frames / fps_window_seconds : 0.0;
            fps_window_seconds = 0.0;
            fps_window_frames = 0;
        }
        ImGui_ImplOpenGL3_NewFrame();
        ImGui_ImplGlfw_NewFrame();
        ImGui::NewFrame();
        handle_input();
        update_simulation(options_.fixed_frame_seconds > 0.0 ? options_.fixed_frame_seconds
                                                             : std::min(wall, 0.1));
        update_overlays();
        draw_panel();
        ImGui::Render();

        int width = 0, height = 0;
        glfwGetFramebufferSize(window, &width, &height);
        if (width > 0 && height > 0) {
            draw_.width = width;
            draw_.height = height;
            draw_.camera = orbit_.camera();
            draw_.show_leaves = show_leaves_;
            draw_.show_lines = !line_points_.empty();
            draw_.show_points = !contact_points_.empty();
            glBindFramebuffer(GL_FRAMEBUFFER, 0);
            renderer_.draw(draw_);
        }
        ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
        glfwSwapBuffers(window);
        ++report.frames;
    }
    report.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    report.frames_per_second =
        report.seconds > 0.0 ? static_cast<double>(report.frames) / report.seconds : 0.0;
    report.simulated_seconds = time_;
    report.contacts = contacts_.contacts.size();
    report.edits = tree_ ? tree_->edits().size() : 0;
    return report;
}

void on_scroll(GLFWwindow* window, double /*x*/, double y) {
    if (auto* viewer = static_cast<Viewer*>(glfwGetWindowUserPointer(window))) viewer->scroll_ += y;
}

}  // namespace

Result<ViewerReport> run_viewer(const ViewerOptions& options) {
    GlContextOptions context_options;
    context_options.width = options.width;
    context_options.height = options.height;
    context_options.visible = !options.hidden;
    context_options.title = "treecage — " + options.source;
    context_options.vsync = options.max_frames < 0;
    Result<GlContext> context = GlContext::create(context_options);
    if (!context) return context.error();
    Result<TreeRenderer> renderer = TreeRenderer::create();
    if (!renderer) return renderer.error();
    auto viewer = std::make_unique<Viewer>(options, *context, std::move(renderer).value());
    if (Status loaded = viewer->load(options.source); !loaded) return loaded.error();
    // Our scroll callback first: ImGui's backend chains to it.
    glfwSetWindowUserPointer(context->window(), viewer.get());
    glfwSetScrollCallback(context->window(), on_scroll);

    IMGUI_CHECKVERSION();
    ImGui::CreateContext();
    ImGui::GetIO().IniFilename = nullptr;  // no imgui.ini in the working folder
    ImGui::StyleColorsDark();
    ImGui_ImplGlfw_InitForOpenGL(context->window(), true);
    ImGui_ImplOpenGL3_Init("#version 330");
    Result<ViewerReport> report = viewer->run_with_edits();
    ImGui_ImplOpenGL3_Shutdown();
    ImGui_ImplGlfw_Shutdown();
    ImGui::DestroyContext();
    glfwSetWindowUserPointer(context->window(), nullptr);
    viewer.reset();  // GL objects go while the context is current
    return report;
}

}  // namespace treecage
