// The interactive viewer. One loop: events (GLFW callbacks → CameraController, one event at a
// time, so a quick click between two frames is not lost), the frame's drag into the cage edits,
// simulation to the frame's time, upload of the controls (GPU deformation) and of the CPU
// deformer's normals (smooth shading), drawing, the ImGui panel. Every per-frame buffer (lines,
// points, widget rectangles) is a member vector that keeps its storage.

#include "treecage/viewer/viewer_app.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <initializer_list>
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
#include "treecage/viewer/camera_controller.hpp"
#include "treecage/viewer/gl_context.hpp"
#include "treecage/viewer/overlays.hpp"
#include "treecage/viewer/tree_renderer.hpp"

namespace treecage {
namespace {

constexpr float degrees = std::numbers::pi_v<float> / 180.0f;
constexpr double wind_clip_seconds = 60.0;  // range of the time slider for wind
constexpr std::int64_t ready_frame = 4;     // the frame after which --ready-file is written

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

// JSON text of a string: quotes, backslashes and control characters escaped.
std::string json_string(const std::string& text) {
    std::string out = "\"";
    for (const char c : text) {
        if (c == '"' || c == '\\') {
            out += '\\';
            out += c;
        } else if (static_cast<unsigned char>(c) < 0x20) {
            std::array<char, 8> code{};
            std::snprintf(code.data(), code.size(), "\\u%04x", static_cast<unsigned>(c));
            out += code.data();
        } else {
            out += c;
        }
    }
    return out + "\"";
}

std::string json_number(double value) {
    if (!std::isfinite(value)) return "null";
    std::array<char, 32> text{};
    std::snprintf(text.data(), text.size(), "%.9g", value);
    return text.data();
}

// "[a, b, ...]" of numbers.
std::string json_array(std::initializer_list<double> values) {
    std::string out = "[";
    for (const double value : values) {
        if (out.size() > 1) out += ", ";
        out += json_number(value);
    }
    out += "]";
    return out;
}

std::string json_vec3(glm::vec3 v) {
    return json_array({v.x, v.y, v.z});
}

std::string json_rect(const WindowRect& r) {
    return json_array({r.x, r.y, r.width, r.height});
}

// A named panel widget's rectangle in window pixels, for the state dump.
struct WidgetRect {
    const char* name;
    WindowRect rect;
};

class Viewer {
public:
    Viewer(const ViewerOptions& options, GlContext& context, TreeRenderer renderer)
        : options_(options), context_(context), renderer_(std::move(renderer)) {
        settings_ = options.timeline;
        playing_ = options.play;
        show_cages_ = options.show_cages;
        show_contacts_ = options.show_contacts;
        smooth_shading_ = !options.flat_shading;
        std::snprintf(source_text_.data(), source_text_.size(), "%s", options.source.c_str());
        std::snprintf(edits_text_.data(), edits_text_.size(), "%s",
                      options.edits_path.empty() ? "edits.json" : options.edits_path.c_str());
        wind_ = settings_.wind;
        widgets_.reserve(32);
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

    // GLFW callbacks, one event each (installed before ImGui's, which chain to them).
    static Viewer* of(GLFWwindow* window) {
        return static_cast<Viewer*>(glfwGetWindowUserPointer(window));
    }
    static void on_cursor(GLFWwindow* window, double x, double y) {
        if (Viewer* viewer = of(window)) viewer->input_.cursor_moved(x, y);
    }
    static void on_button(GLFWwindow* window, int button, int action, int mods) {
        Viewer* viewer = of(window);
        if (viewer == nullptr || (action != GLFW_PRESS && action != GLFW_RELEASE)) return;
        MouseButton which = MouseButton::left;
        if (button == GLFW_MOUSE_BUTTON_RIGHT)
            which = MouseButton::right;
        else if (button == GLFW_MOUSE_BUTTON_MIDDLE)
            which = MouseButton::middle;
        else if (button != GLFW_MOUSE_BUTTON_LEFT)
            return;  // side buttons do nothing
        viewer->input_.button(which, action == GLFW_PRESS, (mods & GLFW_MOD_SHIFT) != 0);
    }
    static void on_scroll(GLFWwindow* window, double /*x*/, double y) {
        if (Viewer* viewer = of(window)) viewer->input_.scrolled(y);
    }
    static void on_key(GLFWwindow* window, int key, int /*scancode*/, int action, int /*mods*/) {
        Viewer* viewer = of(window);
        if (viewer == nullptr || action != GLFW_PRESS) return;
        if (key == GLFW_KEY_SPACE) viewer->input_.key(Key::space, true);
        if (key == GLFW_KEY_ESCAPE) viewer->input_.key(Key::escape, true);
    }

private:
    Status adopt(TreeModel model, const std::string& source);
    Status rebuild_kind();
    void prepare_input();
    void apply_input();
    void update_simulation(double frame_seconds);
    void update_overlays();
    void draw_panel();
    void note_widget(const char* name) {
        const ImVec2 min = ImGui::GetItemRectMin(), max = ImGui::GetItemRectMax();
        widgets_.push_back({name, {min.x, min.y, max.x - min.x, max.y - min.y}});
    }
    std::string state_json(const ViewerReport& report) const;
    Status write_state(const std::string& path, const ViewerReport& report) const;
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
    CameraController input_;
    DrawSettings draw_;

    double time_ = 0.0;
    float speed_ = 1.0f;
    bool playing_ = true;
    bool show_leaves_ = true;
    bool show_cages_ = false;
    int cage_levels_ = 3;
    bool show_skeleton_ = false;
    bool show_contacts_ = false;
    bool smooth_shading_ = true;
    bool edit_mode_ = false;
    bool ring_mode_ = false;
    float w_ = 0.2f;
    float wind_direction_degrees_ = 0.0f;

    std::vector<glm::vec3> line_points_, line_colours_, contact_points_;
    std::vector<WidgetRect> widgets_;         // this frame's named widgets
    std::array<WindowRect, 1> ui_windows_{};  // the panel, for input blocking
    std::array<char, 512> source_text_{};
    std::array<char, 512> edits_text_{};
    std::string message_;
    bool message_is_error_ = false;
    double fps_ = 0.0;
    double normals_seconds_ = 0.0;  // summed over the frames with smooth shading
    std::int64_t normals_frames_ = 0;
};

Status Viewer::adopt(TreeModel model, const std::string& source) {
    Result<AnimatedTree> tree = AnimatedTree::create(std::move(model), settings_);
    if (!tree) return tree.error();
    if (Status set = renderer_.set_tree(tree->model().mesh, &tree->timeline().binding()); !set)
        return set;
    input_.set_cages(nullptr, {}, 0);  // the old tree's cages go with it
    tree_.emplace(std::move(tree).value());
    wireframe_ = std::make_unique<CageWireframe>(tree_->timeline().rig());
    skeleton_ = std::make_unique<SkeletonOverlay>(tree_->model());
    collisions_.reset();
    contacts_.contacts.clear();
    source_ = source;
    w_ = settings_.global_weight;
    int width = 0, height = 0;
    glfwGetFramebufferSize(context_.window(), &width, &height);
    input_.orbit().frame(
        tree_->model().mesh.positions,
        static_cast<float>(std::max(width, 1)) / static_cast<float>(std::max(height, 1)));
    input_.set_scene_radius(renderer_.scene_radius());
    draw_.ground_height = mesh_bounds(tree_->model().mesh).min.y;
    time_ = 0.0;
    return tree_->advance_to(0.0);
}

Status Viewer::rebuild_kind() {
    TreeModel model = tree_->model();
    const CageRig old_rig = tree_->timeline().rig();
    std::vector<CageEdit> edits = tree_->edits();
    const double time = time_;
    if (Status adopted = adopt(std::move(model), source_); !adopted) return adopted;
    // The wind and growth rigs differ in depth: an edit moves to the cage of the same branch
    // (same segments, so the same vertex numbering) or is dropped.
    const CageRig& rig = tree_->timeline().rig();
    std::vector<CageEdit> kept;
    for (CageEdit& edit : edits) {
        if (edit.cage >= old_rig.cages.size()) continue;
        const std::uint32_t branch = old_rig.cages[edit.cage].branch;
        for (std::uint32_t c = 0; c < rig.cages.size(); ++c)
            if (rig.cages[c].branch == branch &&
                rig.cages[c].vertex_count == old_rig.cages[edit.cage].vertex_count) {
                edit.cage = c;
                kept.push_back(std::move(edit));
                break;
            }
    }
    const std::size_t dropped = edits.size() - kept.size();
    if (Status set = tree_->set_edits(std::move(kept)); !set) return set;
    if (dropped > 0)
        set_message(std::to_string(dropped) + " cage edits dropped: their cages are not in the " +
                        (settings_.kind == ClipKind::growth ? "growth" : "wind") + " rig",
                    true);
    time_ = std::min(time, clip_seconds());
    return tree_->advance_to(time_);
}

// Before the frame's events: what the controller picks from and what the UI holds.
void Viewer::prepare_input() {
    int width = 0, height = 0;
    glfwGetWindowSize(context_.window(), &width, &height);
    input_.set_viewport(width, height);
    input_.set_edit_mode(edit_mode_ && tree_.has_value(), ring_mode_);
    if (tree_) input_.set_cages(&tree_->timeline().rig(), tree_->cage_positions(), cage_levels_);
    // A held widget claims the mouse anywhere; the panel's rectangle claims presses on it.
    // ImGui's own WantCaptureMouse is left out: it comes from the last frame's cursor, which
    // may have left the panel since.
    const ImGuiIO& io = ImGui::GetIO();
    input_.set_ui_capture(ImGui::IsAnyItemActive(), io.WantCaptureKeyboard, ui_windows_);
}

// After the frame's events: the drag goes into the edits, space and Escape take effect.
void Viewer::apply_input() {
    for (int toggles = input_.take_play_toggles(); toggles > 0; --toggles)
        playing_ = !playing_;
    if (input_.quit_requested()) glfwSetWindowShouldClose(context_.window(), GLFW_TRUE);
    const glm::vec3 delta = input_.take_drag_delta();
    const CageSelection& picked = input_.selection();
    if (!tree_ || picked.cage < 0 || delta == glm::vec3(0.0f)) return;
    if (Status dragged =
            tree_->drag(static_cast<std::uint32_t>(picked.cage), picked.vertices, delta);
        !dragged)
        set_message(dragged.error().message, true);
}

void Viewer::update_simulation(double frame_seconds) {
    if (!tree_) return;
    if (playing_) {
        time_ += static_cast<double>(speed_) * frame_seconds;
        if (time_ > clip_seconds()) time_ = settings_.kind == ClipKind::growth ? 0.0 : time_;
    }
    if (Status advanced = tree_->advance_to(time_); !advanced)
        set_message(advanced.error().message, true);
    // Smooth shading: the CPU deformer's normals (for a growth clip the same pass gives the
    // positions, which that clip draws anyway).
    std::span<const float> normals;
    const auto started = std::chrono::steady_clock::now();
    if (smooth_shading_) normals = tree_->cpu_normals();
    Status uploaded = tree_->gpu_deformable() ? renderer_.set_controls(tree_->controls())
                                              : renderer_.set_positions(tree_->cpu_positions());
    if (!uploaded) set_message(uploaded.error().message, true);
    if (smooth_shading_) {
        if (Status set = renderer_.set_normals(normals); !set)
            set_message(set.error().message, true);
        normals_seconds_ +=
            std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
        ++normals_frames_;
    }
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
    const CageSelection& picked = input_.selection();
    if (edit_mode_ && picked.cage >= 0) {
        const std::span<const float> cages = tree_->cage_positions();
        for (std::uint32_t k : picked.vertices) {
            const std::size_t i =
                tree_->timeline().rig().vertex_index(static_cast<std::size_t>(picked.cage), k);
            contact_points_.emplace_back(cages[3 * i], cages[3 * i + 1], cages[3 * i + 2]);
        }
    }
    renderer_.set_points(contact_points_);
}

void Viewer::draw_panel() {
    ImGui::SetNextWindowPos(ImVec2(10, 10), ImGuiCond_FirstUseEver);
    ImGui::SetNextWindowSize(ImVec2(340, 0), ImGuiCond_FirstUseEver);
    ImGui::Begin("treecage");
    widgets_.clear();
    ImGui::Text("%.0f frames/s  (%.2f ms)", fps_, fps_ > 0.0 ? 1000.0 / fps_ : 0.0);
    if (tree_)
        ImGui::Text("%s: %zu vertices, %zu cages", source_.c_str(),
                    tree_->model().mesh.vertex_count(), tree_->timeline().rig().cages.size());

    ImGui::InputText("tree", source_text_.data(), source_text_.size());
    ImGui::SameLine();
    const bool load_clicked = ImGui::Button("Load");
    note_widget("load");
    if (load_clicked) {
        if (Status loaded = load(source_text_.data()); !loaded)
            set_message("cannot load: " + loaded.error().message, true);
        else
            set_message("loaded " + std::string(source_text_.data()), false);
    }

    if (ImGui::CollapsingHeader("Playback", ImGuiTreeNodeFlags_DefaultOpen)) {
        if (ImGui::Button(playing_ ? "Pause" : "Play")) playing_ = !playing_;
        note_widget("play");
        ImGui::SameLine();
        ImGui::SliderFloat("speed", &speed_, 0.0f, 4.0f);
        float time = static_cast<float>(time_);
        const char* label = settings_.kind == ClipKind::growth ? "growth time [s]" : "time [s]";
        if (ImGui::SliderFloat(label, &time, 0.0f, static_cast<float>(clip_seconds())))
            time_ = static_cast<double>(time);
        bool growth = settings_.kind == ClipKind::growth;
        const bool growth_clicked = ImGui::Checkbox("growth clip (seedling to tree)", &growth);
        note_widget("growth clip");
        if (growth_clicked && tree_) {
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
        note_widget("leaves");
        ImGui::SameLine();
        ImGui::Checkbox("skeleton", &show_skeleton_);
        ImGui::Checkbox("cages", &show_cages_);
        note_widget("cages");
        ImGui::SameLine();
        ImGui::SliderInt("levels", &cage_levels_, 1, 8);
        if (ImGui::Checkbox("collision contacts (red)", &show_contacts_) && !show_contacts_)
            contacts_.contacts.clear();
        if (show_contacts_) ImGui::Text("%zu contacts", contacts_.contacts.size());
        ImGui::Checkbox("smooth shading", &smooth_shading_);
        note_widget("smooth shading");
        if (smooth_shading_ && normals_frames_ > 0) {
            ImGui::SameLine();
            ImGui::Text("normals %.2f ms",
                        1e3 * normals_seconds_ / static_cast<double>(normals_frames_));
        }
    }
    if (ImGui::CollapsingHeader("Edit cages", ImGuiTreeNodeFlags_DefaultOpen)) {
        ImGui::Checkbox("drag cage vertices", &edit_mode_);
        note_widget("drag cage vertices");
        ImGui::SameLine();
        ImGui::Checkbox("whole ring", &ring_mode_);
        note_widget("whole ring");
        if (tree_) {
            ImGui::Text("%zu edits", tree_->edits().size());
            ImGui::SameLine();
            const bool undo = ImGui::Button("Undo");
            note_widget("undo");
            if (undo && !tree_->edits().empty()) {
                std::vector<CageEdit> edits = tree_->edits();
                edits.pop_back();
                (void)tree_->set_edits(std::move(edits));
            }
            ImGui::SameLine();
            if (ImGui::Button("Clear")) (void)tree_->set_edits({});
            note_widget("clear");
            ImGui::InputText("file", edits_text_.data(), edits_text_.size());
            const bool save = ImGui::Button("Save edits");
            note_widget("save edits");
            if (save) {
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
            const bool load_edits = ImGui::Button("Load edits");
            note_widget("load edits");
            if (load_edits) {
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
        "pan  wheel: zoom  space: play/pause  Escape: quit");
    const ImVec2 position = ImGui::GetWindowPos(), size = ImGui::GetWindowSize();
    ui_windows_[0] = {position.x, position.y, size.x, size.y};
    ImGui::End();
}

std::string Viewer::state_json(const ViewerReport& report) const {
    GLFWwindow* window = context_.window();
    int x = 0, y = 0, width = 0, height = 0, fb_width = 0, fb_height = 0;
    glfwGetWindowPos(window, &x, &y);
    glfwGetWindowSize(window, &width, &height);
    glfwGetFramebufferSize(window, &fb_width, &fb_height);
    const OrbitCamera& orbit = input_.orbit();
    const Camera camera = orbit.camera();
    std::string json = "{\n";
    json += "  \"frames\": " + std::to_string(report.frames) + ",\n";
    json += "  \"time\": " + json_number(time_) + ",\n";
    json += "  \"playing\": " + std::string(playing_ ? "true" : "false") + ",\n";
    json +=
        "  \"clip\": " + json_string(settings_.kind == ClipKind::growth ? "grow" : "wind") + ",\n";
    json += "  \"window\": {\"x\": " + std::to_string(x) + ", \"y\": " + std::to_string(y) +
            ", \"width\": " + std::to_string(width) + ", \"height\": " + std::to_string(height) +
            "},\n";
    json += "  \"framebuffer\": {\"width\": " + std::to_string(fb_width) +
            ", \"height\": " + std::to_string(fb_height) + "},\n";
    json += "  \"camera\": {\"target\": " + json_vec3(orbit.target) +
            ", \"eye\": " + json_vec3(camera.eye) + ", \"yaw\": " + json_number(orbit.yaw) +
            ", \"pitch\": " + json_number(orbit.pitch) +
            ", \"distance\": " + json_number(orbit.distance) +
            ", \"fov_degrees\": " + json_number(orbit.fov_degrees) +
            ", \"scene_radius\": " + json_number(renderer_.scene_radius()) + "},\n";
    json += "  \"edit_mode\": " + std::string(edit_mode_ ? "true" : "false") +
            ", \"ring_mode\": " + std::string(ring_mode_ ? "true" : "false") +
            ", \"smooth_shading\": " + std::string(smooth_shading_ ? "true" : "false") +
            ", \"cage_levels\": " + std::to_string(cage_levels_) + ",\n";
    const CageSelection& picked = input_.selection();
    json += "  \"selection\": {\"cage\": " + std::to_string(picked.cage) + ", \"vertices\": [";
    for (std::size_t i = 0; i < picked.vertices.size(); ++i) {
        if (i > 0) json += ", ";
        json += std::to_string(picked.vertices[i]);
    }
    json += "]},\n";
    json += "  \"panel\": " + json_rect(ui_windows_[0]) + ",\n";
    json += "  \"widgets\": {";
    for (std::size_t i = 0; i < widgets_.size(); ++i) {
        if (i > 0) json += ", ";
        json += json_string(widgets_[i].name);
        json += ": ";
        json += json_rect(widgets_[i].rect);
    }
    json += "},\n";
    json += "  \"message\": " + json_string(message_) +
            ", \"message_is_error\": " + std::string(message_is_error_ ? "true" : "false") + ",\n";
    json +=
        "  \"edits\": " + (tree_ ? cage_edits_json(tree_->edits()) : std::string("[]")) + "\n}\n";
    return json;
}

Status Viewer::write_state(const std::string& path, const ViewerReport& report) const {
    const std::string json = state_json(report);
    return write_file_atomically(path, [&](std::ostream& out) -> Status {
        out << json;
        return ok_status();
    });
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
        prepare_input();
        glfwPollEvents();  // the callbacks hand every event to input_
        apply_input();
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
            draw_.camera = input_.camera();
            draw_.show_leaves = show_leaves_;
            draw_.smooth_shading = smooth_shading_;
            draw_.show_lines = !line_points_.empty();
            draw_.show_points = !contact_points_.empty();
            glBindFramebuffer(GL_FRAMEBUFFER, 0);
            renderer_.draw(draw_);
        }
        ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
        glfwSwapBuffers(window);
        ++report.frames;
        // The ready state once the panel has its size (ImGui sizes a new window over its first
        // frames), or after the last frame of a shorter run.
        const bool final_frame = options_.max_frames >= 0 && report.frames == options_.max_frames;
        if ((report.frames == ready_frame || (final_frame && report.frames < ready_frame)) &&
            !options_.ready_path.empty())
            if (Status written = write_state(options_.ready_path, report); !written)
                return written.error();
    }
    report.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    report.frames_per_second =
        report.seconds > 0.0 ? static_cast<double>(report.frames) / report.seconds : 0.0;
    report.simulated_seconds = time_;
    report.contacts = contacts_.contacts.size();
    report.edits = tree_ ? tree_->edits().size() : 0;
    report.normals_milliseconds =
        normals_frames_ > 0 ? 1e3 * normals_seconds_ / static_cast<double>(normals_frames_) : 0.0;
    if (!options_.state_path.empty())
        if (Status written = write_state(options_.state_path, report); !written)
            return written.error();
    if (!options_.save_edits_path.empty() && tree_) {
        const std::string json = cage_edits_json(tree_->edits());
        if (Status saved = write_file_atomically(options_.save_edits_path,
                                                 [&](std::ostream& out) -> Status {
                                                     out << json;
                                                     return ok_status();
                                                 });
            !saved)
            return saved.error();
    }
    return report;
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
    // Our callbacks first: ImGui's backend chains to the button, scroll and key ones (it polls
    // the cursor position itself).
    GLFWwindow* window = context->window();
    glfwSetWindowUserPointer(window, viewer.get());
    glfwSetCursorPosCallback(window, &Viewer::on_cursor);
    glfwSetMouseButtonCallback(window, &Viewer::on_button);
    glfwSetScrollCallback(window, &Viewer::on_scroll);
    glfwSetKeyCallback(window, &Viewer::on_key);

    IMGUI_CHECKVERSION();
    ImGui::CreateContext();
    ImGui::GetIO().IniFilename = nullptr;  // no imgui.ini in the working folder
    ImGui::StyleColorsDark();
    ImGui_ImplGlfw_InitForOpenGL(window, true);
    ImGui_ImplOpenGL3_Init("#version 330");
    Result<ViewerReport> report = viewer->run_with_edits();
    ImGui_ImplOpenGL3_Shutdown();
    ImGui_ImplGlfw_Shutdown();
    ImGui::DestroyContext();
    glfwSetCursorPosCallback(window, nullptr);
    glfwSetMouseButtonCallback(window, nullptr);
    glfwSetScrollCallback(window, nullptr);
    glfwSetKeyCallback(window, nullptr);
    glfwSetWindowUserPointer(window, nullptr);
    viewer.reset();  // GL objects go while the context is current
    return report;
}

}  // namespace treecage
