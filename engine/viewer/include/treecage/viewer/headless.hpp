#pragma once
// Pictures and videos of a tree without a window: a hidden GL context (under Xvfb when there is
// no desktop), the GPU deformer for wind frames, the CPU's growth maps for growth frames, PNGs
// through the software renderer's writer, videos through ffmpeg. What `treecage render` and the
// growth_timelapse demo run.

#include <cstdint>
#include <functional>
#include <string>

#include "treecage/engine/timeline.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// What to render.
struct HeadlessRenderSettings {
    /// Clip kind, wind, springs, w, rig, growth (timeline.growth), seeds.
    TimelineSettings timeline;
    /// Wind clips: simulated before the first video frame [s], so the clip starts in motion.
    double warmup_seconds = 3.0;
    /// Video length [s]; growth clips: ≤ 0 = growth_seconds + settle_seconds.
    double duration_seconds = 5.0;
    double settle_seconds = 2.0;   ///< growth clips: after full growth [s]
    double fps = 30.0;             ///< (0, 240]
    std::int64_t max_frames = -1;  ///< cap on video frames; < 0 = no cap

    int width = 1280;  ///< pixels, 2–8192 (even for .mp4)
    int height = 720;
    float yaw_degrees = 25.0f;  ///< camera orbit, as frame_points()
    float pitch_degrees = 8.0f;
    bool leaves = true;
    bool cages = false;     ///< cage wireframes, coloured by level
    bool skeleton = false;  ///< branch skeletons
    /// Smooth: the CPU deformer's vertex normals; false: flat facets.
    bool smooth_shading = true;

    std::string picture_path;   ///< a PNG of the frame at picture_time; empty = none
    double picture_time = 0.0;  ///< simulation time of the picture [s] (0 = rest / seedling)
    std::string video_path;     ///< .mp4, .gif, .webm or .mkv; empty = none
};

/// Per written video frame: frames done, frames in all.
using RenderProgress = std::function<void(std::int64_t done, std::int64_t total)>;

/// What a run did, for the summary.
struct HeadlessRenderReport {
    std::string gl;           ///< renderer and GL version
    std::int64_t frames = 0;  ///< video frames written
    double seconds = 0.0;     ///< wall time of the frames (simulation, deformation, drawing)
    double frames_per_second = 0.0;
};

/// Renders the picture and/or the video. Errors: nothing to write, no display (the message says
/// to use xvfb-run), no ffmpeg for a video, bad settings (named), a write failure (the path).
/// Writes no partial file.
Result<HeadlessRenderReport> render_headless(const TreeModel& model,
                                             const HeadlessRenderSettings& settings,
                                             const RenderProgress& progress = {});

}  // namespace treecage
