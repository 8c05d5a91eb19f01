// GLFW window + GL 3.3 core context. glfwInit/glfwTerminate are reference-counted here, so that
// several contexts (a test's, a viewer's) can come and go in one process.

#include "treecage/viewer/gl_context.hpp"

#include <cstdlib>
#include <mutex>
#include <string>
#include <utility>

#include <epoxy/gl.h>
// epoxy first: GLFW must not include the system GL header.
#include <GLFW/glfw3.h>

namespace treecage {
namespace {

std::mutex glfw_mutex;
int glfw_users = 0;
std::string last_glfw_error;

void remember_glfw_error(int /*code*/, const char* description) {
    last_glfw_error = description != nullptr ? description : "unknown GLFW error";
}

// Starts GLFW for one more user; false (with last_glfw_error set) when it cannot start.
bool acquire_glfw() {
    std::lock_guard lock(glfw_mutex);
    if (glfw_users == 0) {
        glfwSetErrorCallback(remember_glfw_error);
        last_glfw_error.clear();
        if (glfwInit() != GLFW_TRUE) return false;
    }
    ++glfw_users;
    return true;
}

void release_glfw() {
    std::lock_guard lock(glfw_mutex);
    if (--glfw_users == 0) glfwTerminate();
}

}  // namespace

std::string no_display_advice() {
    return "the viewer needs a display (a desktop session, or DISPLAY set to an X server). "
           "Without one, make pictures and videos with `treecage render`, e.g. "
           "`xvfb-run -a treecage render apple --out tree.png` or "
           "`xvfb-run -a treecage render apple --clip wind --video wind.mp4`";
}

Result<GlContext> GlContext::create(const GlContextOptions& options) {
    if (options.width < 1 || options.width > 16384 || options.height < 1 || options.height > 16384)
        return Error{"window size " + std::to_string(options.width) + "x" +
                     std::to_string(options.height) + " is outside 1–16384"};
    const char* display = std::getenv("DISPLAY");
    const char* wayland = std::getenv("WAYLAND_DISPLAY");
    const bool no_display_variable =
        (display == nullptr || *display == '\0') && (wayland == nullptr || *wayland == '\0');
    if (!acquire_glfw()) {
        std::string why = last_glfw_error.empty() ? "glfwInit failed" : last_glfw_error;
        if (no_display_variable) why = "DISPLAY is not set";
        return Error{"cannot open a display (" + why + "): " + no_display_advice()};
    }
    glfwDefaultWindowHints();
    glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
    glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
    glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
    glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
    glfwWindowHint(GLFW_VISIBLE, options.visible ? GLFW_TRUE : GLFW_FALSE);
    glfwWindowHint(GLFW_SAMPLES, options.visible ? 4 : 0);
    GLFWwindow* window =
        glfwCreateWindow(options.width, options.height, options.title.c_str(), nullptr, nullptr);
    if (window == nullptr) {
        const std::string why = last_glfw_error.empty() ? "no reason given" : last_glfw_error;
        release_glfw();
        return Error{"cannot create an OpenGL 3.3 core context (" + why +
                     "): " + no_display_advice()};
    }
    glfwMakeContextCurrent(window);
    if (options.visible) glfwSwapInterval(options.vsync ? 1 : 0);
    GlContext context;
    context.window_ = window;
    return context;
}

GlContext::GlContext(GlContext&& other) noexcept : window_(std::exchange(other.window_, nullptr)) {}

GlContext& GlContext::operator=(GlContext&& other) noexcept {
    if (this != &other) {
        this->~GlContext();
        window_ = std::exchange(other.window_, nullptr);
    }
    return *this;
}

GlContext::~GlContext() {
    if (window_ == nullptr) return;
    glfwDestroyWindow(window_);
    window_ = nullptr;
    release_glfw();
}

void GlContext::make_current() const {
    glfwMakeContextCurrent(window_);
}

std::string GlContext::description() const {
    make_current();
    const auto text = [](GLenum name) {
        const GLubyte* value = glGetString(name);
        return value != nullptr ? std::string(reinterpret_cast<const char*>(value)) : "?";
    };
    return text(GL_RENDERER) + ", OpenGL " + text(GL_VERSION);
}

bool display_available() {
    Result<GlContext> context = GlContext::create({64, 64, false, "probe", false});
    return context.ok();
}

}  // namespace treecage
