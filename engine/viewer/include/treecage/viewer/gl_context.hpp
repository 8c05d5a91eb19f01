#pragma once
// An OpenGL 3.3 core context from GLFW: a window for the viewer, or a hidden one whose
// framebuffer is never shown, for headless pictures (under Xvfb, Mesa's llvmpipe gives GL 4.5).
// GL function pointers come from libepoxy, which resolves them per context on first use.

#include <string>

#include "treecage/model/result.hpp"

struct GLFWwindow;

namespace treecage {

/// How to open the context.
struct GlContextOptions {
    int width = 1280;  ///< window size in screen units, 1–16384
    int height = 720;
    bool visible = false;  ///< false: a hidden window, for offscreen rendering
    std::string title = "treecage";
    bool vsync = true;  ///< visible windows only
};

/// Owns a GLFW window and its GL context (current on the creating thread). Move-only.
class GlContext {
public:
    /// Opens the window and makes its context current. Errors: no display (the message says so
    /// and names `treecage render` under xvfb-run as the way without a desktop), no GL 3.3 core.
    static Result<GlContext> create(const GlContextOptions& options);

    GlContext(GlContext&& other) noexcept;
    GlContext& operator=(GlContext&& other) noexcept;
    GlContext(const GlContext&) = delete;
    GlContext& operator=(const GlContext&) = delete;
    ~GlContext();

    GLFWwindow* window() const { return window_; }
    /// "llvmpipe (LLVM 15.0.6, 256 bits), OpenGL 4.5 (Core Profile) Mesa 22.3.6".
    std::string description() const;
    void make_current() const;

private:
    GlContext() = default;
    GLFWwindow* window_ = nullptr;
};

/// True when a GL 3.3 core context can be opened here (a display is reachable and has GL).
/// Opens and closes a hidden window to find out.
bool display_available();

/// The advice printed when no display can be opened: what to run instead.
std::string no_display_advice();

}  // namespace treecage
