#include "clip_output.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <sstream>

#include "treecage/engine/software_renderer.hpp"

namespace treecage::cli {

void ClipArguments::add_options(CLI::App& command) {
    command.add_option("--fps", fps, "Frames per second of the clip")
        ->check(positive_up_to(1000.0))
        ->capture_default_str();
    command.add_option("--seed", seed, "Seed of the wind (gusts, turbulence)")
        ->capture_default_str();
    command.add_option("--w", w, "Share of the global cage, equation (1)")
        ->check(finite_in(0.0, 1.0))
        ->capture_default_str();
    command
        .add_option("--stiffness", stiffness,
                    "Scale on every branch's bending stiffness (lower sways more)")
        ->check(positive_up_to(100.0))
        ->capture_default_str();
    command.add_option("--threads", threads, "Threads; 0 = all cores")
        ->check(CLI::Range(0, 256))
        ->capture_default_str();
    command.add_flag("!--no-normals", normals, "Do not bake normals");
    command.add_flag("--quiet", quiet, "No progress bar");
    command.add_option("--out", out, "The clip: .glb or .gltf (animated glTF), .tcclip (baked)")
        ->required();
    command.add_option("--picture", picture, "Also write a strip of frames, .png");
    command
        .add_option("--encoding", encoding,
                    "glTF animation: keyframes (a morph target per frame, plays anywhere) or cage "
                    "(SVD modes of the cage motion: compact)")
        ->check(CLI::IsMember({"keyframes", "cage"}))
        ->capture_default_str();
    command
        .add_option("--tolerance", tolerance,
                    "glTF cage encoding: largest position error, relative to the tree's height")
        ->check(finite_in(0.0, 0.1))
        ->capture_default_str();
    command.add_flag("--cage-normals", cage_normals,
                     "glTF cage encoding: morph the normals too (about 2.3x the file; without it "
                     "viewers light the moving tree with its rest normals)");
}

Result<GltfAnimationOptions> ClipArguments::gltf_options() const {
    Result<GltfEncoding> parsed = parse_gltf_encoding(encoding);
    if (!parsed) return Error{"--encoding: " + parsed.error().message};
    GltfAnimationOptions options;
    options.encoding = *parsed;
    options.tolerance = tolerance;
    // keyframes: POSITION and NORMAL targets (exact at the keys). cage: the positions are what
    // the modes reproduce within the tolerance; its normal targets are projections, approximate
    // and as large again, so they are asked for (docs/gltf-export.md).
    options.normals = normals && (options.encoding == GltfEncoding::keyframes || cage_normals);
    return options;
}

void WindArguments::add_options(CLI::App& command, const std::string& default_preset) {
    preset = default_preset;
    command.add_option("--wind", preset, "Wind preset")
        ->check(CLI::IsMember({"calm", "breeze", "strong", "storm"}))
        ->capture_default_str();
    command.add_option("--wind-speed", speed, "Mean wind speed at 10 m [m/s] (default: preset's)")
        ->check(positive_up_to(80.0));
    command
        .add_option("--gusts", gusts,
                    "Gust strength: peak extra speed over the mean speed, 0 = no gusts")
        ->check(finite_in(0.0, 5.0));
    command.add_option("--gust-rate", gust_rate, "Gusts per second on average")
        ->check(finite_in(0.0, 10.0));
    command.add_option("--turbulence", turbulence, "Turbulence intensity (std. dev. / mean speed)")
        ->check(finite_in(0.0, 2.0));
    command
        .add_option("--direction", direction, "Where the wind blows to, degrees from +x towards +z")
        ->check(finite_in(-360.0, 360.0))
        ->capture_default_str();
}

Result<WindSettings> WindArguments::settings() const {
    WindSettings wind;
    if (preset == "calm") {
        wind = WindSettings::calm();
    } else if (preset == "breeze") {
        wind = WindSettings::breeze();
    } else if (preset == "strong") {
        wind = WindSettings::strong();
    } else if (preset == "storm") {
        wind = WindSettings::storm();
    } else {
        return Error{"--wind: unknown preset '" + preset + "' (calm, breeze, strong, storm)"};
    }
    if (speed >= 0.0) {
        if (wind.mean_speed == 0.0f) wind = WindSettings::breeze();  // calm, then a speed
        wind.mean_speed = static_cast<float>(speed);
    }
    if (gusts >= 0.0) wind.gusts.strength = static_cast<float>(gusts);
    if (gust_rate >= 0.0) wind.gusts.rate = static_cast<float>(gust_rate);
    if (turbulence >= 0.0) wind.turbulence.intensity = static_cast<float>(turbulence);
    const double radians = direction * std::numbers::pi / 180.0;
    wind.direction = {static_cast<float>(std::cos(radians)), 0.0f,
                      static_cast<float>(std::sin(radians))};
    if (Status valid = wind.validate("wind"); !valid) return valid.error();
    return wind;
}

Result<ClipInputs> prepare_clip_inputs(const TreeArguments& tree, const WindArguments& wind,
                                       const ClipArguments& clip) {
    if (Result<ClipFileKind> kind = clip_file_kind(clip.out); !kind) return kind.error();
    Result<WindSettings> air = wind.settings();
    if (!air) return air.error();
    if (Result<GltfAnimationOptions> gltf = clip.gltf_options(); !gltf) return gltf.error();
    Result<LoadedTree> loaded = load_tree_argument(tree);
    if (!loaded) return loaded.error();
    return ClipInputs{*air, std::move(loaded).value()};
}

ProgressBar::ProgressBar(bool quiet) : quiet_(quiet), terminal_(::isatty(STDERR_FILENO) != 0) {}

void ProgressBar::operator()(const BakeProgress& progress) {
    if (quiet_ || progress.frame_count == 0) return;
    const double fraction =
        static_cast<double>(progress.frames_done) / static_cast<double>(progress.frame_count);
    const double left =
        progress.frames_done > 0 ? progress.elapsed_seconds * (1.0 / fraction - 1.0) : 0.0;
    if (terminal_) {
        const auto now = std::chrono::steady_clock::now();
        const bool last = progress.frames_done == progress.frame_count;
        if (!last && drawn_ && now - last_draw_ < std::chrono::milliseconds(100)) return;
        last_draw_ = now;
        constexpr int width = 30;
        const int filled = static_cast<int>(fraction * width);
        std::string bar(static_cast<std::size_t>(filled), '#');
        bar.resize(width, '.');
        std::fprintf(stderr, "\r[%s] %3d%% %llu/%llu frames, %.1f s, %.1f s left ", bar.c_str(),
                     static_cast<int>(fraction * 100.0),
                     static_cast<unsigned long long>(progress.frames_done),
                     static_cast<unsigned long long>(progress.frame_count),
                     progress.elapsed_seconds, left);
        drawn_ = true;
        return;
    }
    const int tenth = static_cast<int>(fraction * 10.0);
    if (tenth == last_tenth_ || progress.elapsed_seconds < 1.0) return;
    last_tenth_ = tenth;
    std::fprintf(stderr, "baked %llu/%llu frames (%d%%), %.1f s, %.1f s left\n",
                 static_cast<unsigned long long>(progress.frames_done),
                 static_cast<unsigned long long>(progress.frame_count), tenth * 10,
                 progress.elapsed_seconds, left);
}

void ProgressBar::finish() {
    if (drawn_) std::fputc('\n', stderr);
    drawn_ = false;
}

Result<ClipFileKind> clip_file_kind(const std::string& path) {
    const std::string extension = std::filesystem::path(path).extension().string();
    std::string lower(extension);
    std::transform(lower.begin(), lower.end(), lower.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (lower == ".tcclip") return ClipFileKind::baked_clip;
    if (lower == ".glb" || lower == ".gltf") return ClipFileKind::gltf;
    return Error{"--out: '" + path +
                 "' has no clip extension (.glb or .gltf for animated glTF, .tcclip for the "
                 "baked clip)"};
}

ClipMotion measure_motion(const TreeModel& model, const BakedClip& clip) {
    ClipMotion motion;
    double sum = 0.0;
    for (std::uint64_t f = 0; f < clip.frame_count; ++f) {
        const std::span<const float> frame = clip.frame_positions(f);
        for (std::size_t v = 0; v < clip.vertex_count; ++v) {
            const glm::vec3 rest = model.mesh.positions[v];
            const double dx = frame[3 * v] - rest.x, dy = frame[3 * v + 1] - rest.y,
                         dz = frame[3 * v + 2] - rest.z;
            const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
            sum += d;
            if (d > motion.max_displacement) {
                motion.max_displacement = d;
                motion.max_frame = f;
            }
        }
    }
    const double samples = static_cast<double>(clip.frame_count * clip.vertex_count);
    motion.mean_displacement = samples > 0 ? sum / samples : 0.0;
    return motion;
}

Status write_clip_picture(const TreeModel& model, const BakedClip& clip, int count,
                          const std::string& path) {
    if (clip.frame_count == 0) return Error{path + ": the clip has no frames to show"};
    count = static_cast<int>(
        std::min<std::uint64_t>(static_cast<std::uint64_t>(count), clip.frame_count));
    std::vector<std::uint64_t> frames;
    for (int i = 0; i < count; ++i)
        frames.push_back(count == 1 ? clip.frame_count - 1
                                    : (clip.frame_count - 1) * static_cast<std::uint64_t>(i) /
                                          static_cast<std::uint64_t>(count - 1));
    // Frame every shown pose, and the rest pose, with one camera, so the strip compares.
    std::vector<glm::vec3> points(model.mesh.positions);
    for (std::uint64_t f : frames) {
        const std::span<const float> p = clip.frame_positions(f);
        for (std::size_t v = 0; v < clip.vertex_count; v += 7)
            points.emplace_back(p[3 * v], p[3 * v + 1], p[3 * v + 2]);
    }
    const float aspect = 0.75f;
    const Camera camera = frame_points(points, 25.0f, 8.0f, aspect);
    RenderOptions options;
    options.height = 640;
    options.width = static_cast<int>(static_cast<float>(options.height) * aspect);
    Mesh mesh = model.mesh;
    std::vector<Image> images;
    for (std::uint64_t f : frames) {
        const std::span<const float> p = clip.frame_positions(f);
        for (std::size_t v = 0; v < clip.vertex_count; ++v)
            mesh.positions[v] = {p[3 * v], p[3 * v + 1], p[3 * v + 2]};
        if (clip.has_normals()) {
            const std::span<const float> n = clip.frame_normals(f);
            for (std::size_t v = 0; v < clip.vertex_count; ++v)
                mesh.normals[v] = {n[3 * v], n[3 * v + 1], n[3 * v + 2]};
        }
        Result<Image> image = render_tree(mesh, options, camera);
        if (!image) return Error{path + ": " + image.error().message};
        images.push_back(std::move(image).value());
    }
    return write_png(side_by_side(images, 6), path);
}

Result<WrittenClip> write_clip(const TreeModel& model, const BakedClip& clip,
                               const ClipArguments& arguments, const Binding* binding) {
    Result<ClipFileKind> kind = clip_file_kind(arguments.out);
    if (!kind) return kind.error();
    WrittenClip written;
    if (*kind == ClipFileKind::baked_clip) {
        if (Status saved = write_baked_clip(clip, arguments.out); !saved) return saved.error();
        std::error_code ignored;
        const std::uintmax_t bytes = std::filesystem::file_size(arguments.out, ignored);
        written.bytes = ignored ? 0 : static_cast<std::uint64_t>(bytes);
        written.details = "baked clip (docs/baked-clip-format.md)";
        return written;
    }
    Result<GltfAnimationOptions> options = arguments.gltf_options();
    if (!options) return options.error();
    Result<GltfAnimationReport> report =
        save_animated_gltf(model, clip, binding, arguments.out, *options);
    if (!report) return report.error();
    written.bytes = report->bytes;
    std::ostringstream details;
    details << "glTF, " << to_string(report->encoding) << " encoding, " << report->targets
            << " morph targets, max error " << report->max_error_relative << " × height, "
            << human_bytes(static_cast<std::uint64_t>(report->bytes_per_second))
            << " per second of animation";
    written.details = details.str();
    return written;
}

void print_timings(const BakedClip& clip, double write_seconds, double total_seconds) {
    const BakeTimings& t = clip.timings;
    std::printf("timing:    setup %.3f s, sim %.3f s, deform %.3f s", t.setup_seconds,
                t.sim_seconds, t.deform_seconds);
    if (t.growth_seconds > 0.0) std::printf(", growth %.3f s", t.growth_seconds);
    std::printf(", bake %.3f s, write %.3f s, total %.3f s\n", t.total_seconds, write_seconds,
                total_seconds);
    if (clip.frame_count > 0 && t.total_seconds > 0.0)
        std::printf(
            "           %.2f ms per frame, %.0f frames/s (setup excluded)\n",
            1e3 * (t.total_seconds - t.setup_seconds) / static_cast<double>(clip.frame_count),
            static_cast<double>(clip.frame_count) /
                std::max(1e-9, t.total_seconds - t.setup_seconds));
}

std::string human_bytes(std::uint64_t bytes) {
    std::ostringstream out;
    out.precision(3);
    if (bytes >= (std::uint64_t{1} << 30))
        out << static_cast<double>(bytes) / static_cast<double>(std::uint64_t{1} << 30) << " GiB";
    else if (bytes >= (std::uint64_t{1} << 20))
        out << static_cast<double>(bytes) / static_cast<double>(std::uint64_t{1} << 20) << " MiB";
    else if (bytes >= 1024)
        out << static_cast<double>(bytes) / 1024.0 << " KiB";
    else
        out << bytes << " B";
    return out.str();
}

}  // namespace treecage::cli
