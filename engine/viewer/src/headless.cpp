#include "treecage/viewer/headless.hpp"

#include <chrono>
#include <cmath>
#include <optional>
#include <vector>

#include "treecage/engine/software_renderer.hpp"
#include "treecage/viewer/animated_tree.hpp"
#include "treecage/viewer/gl_context.hpp"
#include "treecage/viewer/overlays.hpp"
#include "treecage/viewer/tree_renderer.hpp"
#include "treecage/viewer/video_writer.hpp"

namespace treecage {
namespace {

// Everything one frame needs, built once: the renderer, the overlays and their scratch.
struct FrameMaker {
    TreeRenderer renderer;
    DrawSettings draw;
    CageWireframe wireframe;
    SkeletonOverlay skeleton;
    bool cages = false;
    bool skeleton_lines = false;
    std::vector<glm::vec3> line_points, line_colours;

    Result<Image> make(AnimatedTree& tree) {
        Status uploaded = tree.gpu_deformable() ? renderer.set_controls(tree.controls())
                                                : renderer.set_positions(tree.cpu_positions());
        if (!uploaded) return uploaded.error();
        if (draw.smooth_shading)
            if (Status normals = renderer.set_normals(tree.cpu_normals()); !normals)
                return normals.error();
        if (cages || skeleton_lines) {
            line_points.clear();
            line_colours.clear();
            if (cages)
                wireframe.append_lines(tree.cage_positions(), 1 << 20, line_points, line_colours);
            if (skeleton_lines)
                skeleton.append_lines(tree.cpu_positions(), line_points, line_colours);
            renderer.set_lines(line_points, line_colours);
        }
        return renderer.render_image(draw);
    }
};

}  // namespace

Result<HeadlessRenderReport> render_headless(const TreeModel& model,
                                             const HeadlessRenderSettings& settings,
                                             const RenderProgress& progress) {
    if (settings.picture_path.empty() && settings.video_path.empty())
        return Error{"nothing to render: give a picture (--out) or a video (--video)"};
    if (!(settings.fps > 0.0 && settings.fps <= 240.0))
        return Error{"fps " + std::to_string(settings.fps) + " is outside (0, 240]"};
    if (!std::isfinite(settings.picture_time) || settings.picture_time < 0.0)
        return Error{"time must be finite and ≥ 0"};
    if (!std::isfinite(settings.warmup_seconds) || settings.warmup_seconds < 0.0 ||
        settings.warmup_seconds > 3600.0)
        return Error{"warm-up must be in [0, 3600] s"};
    const bool growth = settings.timeline.kind == ClipKind::growth;
    const double duration =
        growth && settings.duration_seconds <= 0.0
            ? static_cast<double>(settings.timeline.growth.growth_seconds) + settings.settle_seconds
            : settings.duration_seconds;
    if (!settings.video_path.empty() &&
        !(std::isfinite(duration) && duration > 0.0 && duration <= 3600.0))
        return Error{"clip duration must be in (0, 3600] s"};

    // Open the video first: no ffmpeg or a bad path fails before any work.
    std::optional<VideoWriter> video;
    if (!settings.video_path.empty()) {
        Result<VideoWriter> opened =
            VideoWriter::open(settings.video_path, settings.width, settings.height, settings.fps);
        if (!opened) return opened.error();
        video.emplace(std::move(opened).value());
    }
    Result<GlContext> context = GlContext::create({64, 64, false, "treecage render", false});
    if (!context) {
        // The context's own advice is the viewer's (use `treecage render`); say what helps here.
        const std::string& message = context.error().message;
        return Error{
            "offscreen rendering needs an X display for its hidden OpenGL context and "
            "none opens (" +
            message.substr(0, message.find("):") + 1) +
            "): run it under a virtual one, e.g. `xvfb-run -a treecage render apple "
            "--out tree.png`"};
    }
    Result<AnimatedTree> tree = AnimatedTree::create(model, settings.timeline);
    if (!tree) return tree.error();
    Result<TreeRenderer> renderer = TreeRenderer::create();
    if (!renderer) return renderer.error();
    const Binding* binding = tree->gpu_deformable() ? &tree->timeline().binding() : nullptr;
    if (Status set = renderer->set_tree(tree->model().mesh, binding); !set) return set.error();

    FrameMaker maker{std::move(renderer).value(),
                     DrawSettings{},
                     CageWireframe(tree->timeline().rig()),
                     SkeletonOverlay(tree->model()),
                     settings.cages,
                     settings.skeleton,
                     {},
                     {}};
    maker.draw.width = settings.width;
    maker.draw.height = settings.height;
    maker.draw.show_leaves = settings.leaves;
    maker.draw.smooth_shading = settings.smooth_shading;
    maker.draw.show_lines = settings.cages || settings.skeleton;
    maker.draw.camera =
        frame_points(model.mesh.positions, settings.yaw_degrees, settings.pitch_degrees,
                     static_cast<float>(settings.width) / static_cast<float>(settings.height));
    maker.draw.ground_height = mesh_bounds(model.mesh).min.y;

    HeadlessRenderReport report;
    report.gl = context->description();
    if (!settings.picture_path.empty()) {
        if (Status advanced = tree->advance_to(settings.picture_time); !advanced)
            return advanced.error();
        Result<Image> picture = maker.make(*tree);
        if (!picture) return picture.error();
        if (Status written = write_png(*picture, settings.picture_path); !written)
            return written.error();
    }
    if (video) {
        const double start = growth ? 0.0 : settings.warmup_seconds;
        std::int64_t frames =
            std::max<std::int64_t>(1, std::llround(duration * settings.fps) + (growth ? 1 : 0));
        if (settings.max_frames >= 0) frames = std::min(frames, settings.max_frames);
        if (frames < 1) return Error{"no video frames to write (--frames 0)"};
        const auto started = std::chrono::steady_clock::now();
        for (std::int64_t f = 0; f < frames; ++f) {
            const double time = start + static_cast<double>(f) / settings.fps;
            if (Status advanced = tree->advance_to(time); !advanced) return advanced.error();
            Result<Image> frame = maker.make(*tree);
            if (!frame) return frame.error();
            if (Status written = video->write(*frame); !written) return written.error();
            if (progress) progress(f + 1, frames);
        }
        report.seconds =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
        report.frames = frames;
        report.frames_per_second =
            report.seconds > 0.0 ? static_cast<double>(frames) / report.seconds : 0.0;
        if (Status finished = video->finish(); !finished) return finished.error();
    }
    return report;
}

}  // namespace treecage
