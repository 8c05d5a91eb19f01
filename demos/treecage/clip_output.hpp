#pragma once
// What `treecage wind` and `treecage grow` share: the options every bake takes, the progress
// bar, writing the clip in the form its file name asks for, the preview picture, and the
// summary printed at the end.

#include <chrono>
#include <cstdint>
#include <string>

#include <CLI/CLI.hpp>

#include "cli.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/engine/baked_clip.hpp"
#include "treecage/engine/gltf_animation.hpp"
#include "treecage/engine/timeline.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage::cli {

/// Options of a bake besides the tree, the wind and the clip's length.
struct ClipArguments {
    double fps = 30.0;
    std::uint64_t seed = 1;
    float w = 0.2f;
    float stiffness = 0.2f;  ///< SpringSettings::stiffness_scale
    int threads = 0;
    bool normals = true;
    bool quiet = false;
    std::string out;
    std::string picture;
    std::string encoding = "keyframes";  ///< glTF: keyframes or cage
    double tolerance = 1e-4;             ///< glTF cage encoding, × tree height
    bool cage_normals = false;           ///< glTF cage encoding: NORMAL targets too

    /// Adds --fps, --seed, --w, --stiffness, --threads, --no-normals, --quiet, --out, --picture,
    /// --encoding, --tolerance, --cage-normals.
    void add_options(CLI::App& command);
    /// The glTF export's options from --encoding and --tolerance.
    Result<GltfAnimationOptions> gltf_options() const;
};

/// Options of the air, on top of a named preset (breeze, strong, storm, calm).
struct WindArguments {
    std::string preset;
    double speed = -1.0;       ///< m/s at 10 m; < 0 = the preset's
    double gusts = -1.0;       ///< gust strength, fraction of the mean speed; < 0 = preset's
    double gust_rate = -1.0;   ///< gusts per second; < 0 = the preset's
    double turbulence = -1.0;  ///< turbulence intensity; < 0 = the preset's
    double direction = 0.0;    ///< degrees from +x towards +z (where the wind blows to)

    /// Adds --wind, --wind-speed, --gusts, --gust-rate, --turbulence, --direction.
    void add_options(CLI::App& command, const std::string& default_preset);
    /// The preset with the overrides applied; errors name the option.
    Result<WindSettings> settings() const;
};

/// What a bake command checks and loads before the long work: the output's form and the glTF
/// options (so a bad --out or --encoding fails at once), the wind, and the tree.
struct ClipInputs {
    WindSettings wind;
    LoadedTree tree;
};
Result<ClipInputs> prepare_clip_inputs(const TreeArguments& tree, const WindArguments& wind,
                                       const ClipArguments& clip);

/// Draws a bar on stderr when it is a terminal ("[#####.....] 50% 150/300 frames, 0.4 s, 0.4 s
/// left"); elsewhere (logs, CI) a line at every tenth once the bake has taken a second.
class ProgressBar {
public:
    explicit ProgressBar(bool quiet);
    void operator()(const BakeProgress& progress);
    /// Ends the bar's line.
    void finish();

private:
    bool quiet_ = false;
    bool terminal_ = false;
    bool drawn_ = false;
    int last_tenth_ = -1;
    std::chrono::steady_clock::time_point last_draw_{};
};

/// Output formats, by the file name's extension.
enum class ClipFileKind { baked_clip, gltf };

/// The form `path` asks for: .tcclip → the baked clip (docs/baked-clip-format.md), .glb/.gltf →
/// animated glTF. Anything else is an error that lists the choices.
Result<ClipFileKind> clip_file_kind(const std::string& path);

/// How far the clip moves the tree from its rest pose.
struct ClipMotion {
    double max_displacement = 0.0;   ///< largest vertex distance from rest over all frames [m]
    std::uint64_t max_frame = 0;     ///< the frame where it happens
    double mean_displacement = 0.0;  ///< mean over all vertices and frames [m]
};
ClipMotion measure_motion(const TreeModel& model, const BakedClip& clip);

/// Writes a row of `count` evenly spaced frames of the clip (first to last) as a PNG, framed
/// so that every frame fits. Errors name the path.
Status write_clip_picture(const TreeModel& model, const BakedClip& clip, int count,
                          const std::string& path);

/// What write_clip() wrote.
struct WrittenClip {
    std::uint64_t bytes = 0;
    std::string details;  ///< e.g. "cage encoding, 3 morph targets, max error 5.6e-05 × height"
};

/// Writes the clip to `path` in the form its extension names. `binding`: the wind clip's (for
/// the glTF cage encoding; may be null).
Result<WrittenClip> write_clip(const TreeModel& model, const BakedClip& clip,
                               const ClipArguments& arguments, const Binding* binding);

/// Prints the timing lines of a bake ("timing: setup …, sim …") and the write time.
void print_timings(const BakedClip& clip, double write_seconds, double total_seconds);

/// "1.2 MB" style.
std::string human_bytes(std::uint64_t bytes);

}  // namespace treecage::cli
