#pragma once
// The interactive viewer: a GLFW window with the tree deformed on the GPU, an orbit camera, and
// a Dear ImGui panel for playback, the wind, w, growth, overlays and cage editing (the paper's
// interactive mode: drag a cage vertex or ring, the tree follows; save the edits as EDITS.json
// for `treecage deform --edit`). Controls are listed in docs/viewer.md.

#include <cstddef>
#include <cstdint>
#include <string>

#include "treecage/engine/timeline.hpp"
#include "treecage/model/result.hpp"

namespace treecage {

/// How the viewer starts.
struct ViewerOptions {
    std::string source = "apple";  ///< preset name or tree file (.glb, .gltf, .obj)
    std::uint32_t seed = 1;        ///< of a preset tree
    float detail = 1.0f;           ///< of a preset tree
    TimelineSettings timeline;     ///< clip kind, wind, w, rig
    std::string edits_path;        ///< cage edits loaded at start; empty = none
    int width = 1280;              ///< window size
    int height = 800;
    bool hidden = false;           ///< a hidden window: headless runs (demos, smoke tests)
    std::int64_t max_frames = -1;  ///< stop after this many frames; < 0 = until closed
    bool play = true;              ///< start playing
    bool show_cages = false;
    bool show_contacts = false;  ///< collision contacts (red) from the start
    /// Fixed simulation step per frame [s] instead of wall time (reproducible headless runs);
    /// ≤ 0 = wall time.
    double fixed_frame_seconds = 0.0;
    bool flat_shading = false;  ///< start with flat facets instead of smooth vertex normals
    /// The viewer's state as JSON (camera, window, panel and widget rectangles, selection,
    /// edits, message; docs/viewer.md) written at exit; empty = none.
    std::string state_path;
    /// The same state written once after the fourth frame is drawn (the panel has its size by
    /// then), so that a script driving the window knows where things are; empty = none.
    std::string ready_path;
    /// The cage edits (EDITS.json) written at exit; empty = none.
    std::string save_edits_path;
};

/// What a run did.
struct ViewerReport {
    std::int64_t frames = 0;
    double seconds = 0.0;  ///< wall time
    double frames_per_second = 0.0;
    double simulated_seconds = 0.0;  ///< time on the clip at the end
    std::string gl;                  ///< renderer, GL version
    std::size_t contacts = 0;        ///< collision contacts in the last frame (when shown)
    std::size_t edits = 0;           ///< cage edits at the end
    /// Mean CPU time per frame of the normals for smooth shading (deformer with normals, growth
    /// maps, upload) [ms]; 0 when flat.
    double normals_milliseconds = 0.0;
};

/// Opens the window and runs until it is closed (Escape, or max_frames). Errors: no display (the
/// message points to `treecage render`), the first tree fails to load or rig, a state or edits
/// file that cannot be written at exit (the path). Later load failures are shown in the panel
/// and the viewer keeps running.
Result<ViewerReport> run_viewer(const ViewerOptions& options);

}  // namespace treecage
