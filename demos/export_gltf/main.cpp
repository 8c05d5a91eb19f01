// export_gltf: bakes a wind clip of the default tree and writes it as animated glTF (morph
// targets driven by a weights channel, docs/gltf-export.md), printing where and how big. The
// library calls a game-engine pipeline would make, in order, with nothing else around them.

#include <cstdio>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>

#include "treecage/engine/generator.hpp"
#include "treecage/engine/gltf_animation.hpp"
#include "treecage/engine/timeline.hpp"

int main(int argc, char** argv) {
    using namespace treecage;
    CLI::App app{"export_gltf: the default tree in the wind, as an animated .glb"};
    std::string out = "default-tree-wind.glb", encoding = "cage";
    double seconds = 10.0, fps = 30.0;
    float detail = 1.0f;
    app.add_option("--out", out, "Output: .glb or .gltf")->capture_default_str();
    app.add_option("--encoding", encoding, "keyframes or cage")->capture_default_str();
    app.add_option("--seconds", seconds, "Clip length [s]")->capture_default_str();
    app.add_option("--fps", fps, "Frames per second")->capture_default_str();
    app.add_option("--detail", detail, "Mesh detail of the tree")->capture_default_str();
    CLI11_PARSE(app, argc, argv);

    auto fail = [](const Error& error) {
        std::fprintf(stderr, "export_gltf: error: %s\n", error.message.c_str());
        return 1;
    };
    Result<TreeParameters> preset = preset_parameters(default_preset_name());
    if (!preset) return fail(preset.error());
    GenerateOptions generate;
    generate.detail = detail;
    Result<TreeModel> model = generate_tree(*preset, generate);
    if (!model) return fail(model.error());

    // 1. Bake: springs → cages → mean value coordinates, every frame.
    WindClipSettings wind;
    wind.duration_seconds = seconds;
    wind.fps = fps;
    wind.wind = WindSettings::strong();
    // 2. The binding the clip was baked with, handed out by the bake, gives the cage encoding
    // its targets.
    std::unique_ptr<Binding> binding;
    Result<BakedClip> clip = bake_wind_clip(*model, wind, {}, nullptr, &binding);
    if (!clip) return fail(clip.error());
    // 3. Export.
    Result<GltfEncoding> chosen = parse_gltf_encoding(encoding);
    if (!chosen) return fail(chosen.error());
    GltfAnimationOptions options;
    options.encoding = *chosen;
    Result<GltfAnimationReport> report =
        save_animated_gltf(*model, *clip, binding.get(), out, options);
    if (!report) return fail(report.error());

    std::printf("baked %llu frames of %zu vertices in %.2f s\n",
                static_cast<unsigned long long>(clip->frame_count), model->mesh.vertex_count(),
                clip->timings.total_seconds);
    std::printf(
        "wrote %s: %.2f MiB (%.2f MiB per second of animation), %s encoding, %zu morph "
        "targets, max error %.2g × height, in %.2f s\n",
        out.c_str(), static_cast<double>(report->bytes) / (1024.0 * 1024.0),
        report->bytes_per_second / (1024.0 * 1024.0),
        std::string(to_string(report->encoding)).c_str(), report->targets,
        report->max_error_relative, report->seconds);
    return 0;
}
