// bench_export: the animated glTF export of the default tree (apple preset, detail 1, as
// `treecage generate` makes it) for a 10 s, 30 fps strong-wind clip (WindSettings::strong(), what
// `treecage wind` bakes by default) and a growth clip. Prints, from one run: the median export
// time of each encoding and option set as a ratio to the bake of the same clip, the bytes per
// second of animation, the cage / keyframes size ratios (default options, and like for like
// without normals), and the cage encoding's achieved error. --smoke runs a tiny tree and a short
// clip once.

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/gltf_animation.hpp"
#include "treecage/engine/timeline.hpp"

namespace {

using namespace treecage;

std::string load_average() {
    std::ifstream in("/proc/loadavg");
    std::string one, five, fifteen;
    in >> one >> five >> fifteen;
    return one + " " + five + " " + fifteen;
}

template <class T>
T must(Result<T> result, const char* what) {
    if (!result) {
        std::fprintf(stderr, "bench_export: %s: %s\n", what, result.error().message.c_str());
        std::exit(1);
    }
    return std::move(result).value();
}

struct Measured {
    GltfAnimationReport report;
    double median_seconds = 0.0;
    double cpu_seconds = 0.0;  // process CPU time per export (all threads): robust to load
};

Measured export_median(const TreeModel& tree, const BakedClip& clip, const Binding* binding,
                       const std::string& path, const GltfAnimationOptions& options, int repeats) {
    Measured measured;
    const std::clock_t cpu_start = std::clock();
    measured.median_seconds = bench::median_seconds(repeats, [&] {
        measured.report = must(save_animated_gltf(tree, clip, binding, path, options), "export");
    });
    // median_seconds runs one warm-up call and `repeats` timed ones.
    measured.cpu_seconds = static_cast<double>(std::clock() - cpu_start) / CLOCKS_PER_SEC /
                           static_cast<double>(repeats + 1);
    return measured;
}

GltfAnimationOptions options_of(GltfEncoding encoding, bool normals, bool quantize) {
    GltfAnimationOptions options;
    options.encoding = encoding;
    options.normals = normals;
    options.quantize = quantize;
    return options;
}

void print_export(const char* name, const Measured& m, double bake_seconds) {
    const GltfAnimationReport& r = m.report;
    std::printf(
        "  %-34s %8.3f s (%.3f × the bake, CPU %.3f s)  %9.2f MiB  %8.3f MiB/s of animation  "
        "%4zu targets (%zu int16)  max error %.2e × height  normals %.1e  basis %s\n",
        name, m.median_seconds, m.median_seconds / bake_seconds, m.cpu_seconds,
        static_cast<double>(r.bytes) / (1 << 20), r.bytes_per_second / (1 << 20), r.targets,
        r.quantized_targets, r.max_error_relative, r.max_normal_error, r.basis.c_str());
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    std::printf("bench_export: animated glTF export%s\n", smoke ? " (smoke)" : "");
    std::printf("load average at start: %s\n", load_average().c_str());
    const int repeats = smoke ? 1 : 3;

    TreeParameters parameters = must(preset_parameters("apple"), "preset");
    GenerateOptions generate;
    generate.detail = smoke ? 0.1f : 1.0f;
    const TreeModel tree = must(generate_tree(parameters, generate), "generate");
    std::printf("tree: apple, detail %.1f: %zu vertices, %zu triangles, %zu branches\n",
                static_cast<double>(generate.detail), tree.mesh.vertex_count(),
                tree.mesh.triangle_count(), tree.branches.size());

    const std::filesystem::path folder = std::filesystem::temp_directory_path() /
                                         ("treecage-bench-export-" + std::to_string(::getpid()));
    std::filesystem::create_directories(folder);
    const std::string path = (folder / "clip.glb").string();

    // Wind: the bake, then each export of the same clip.
    WindClipSettings wind;
    wind.wind = WindSettings::strong();
    wind.duration_seconds = smoke ? 1.0 : 10.0;
    wind.fps = smoke ? 10.0 : 30.0;
    wind.warmup_seconds = smoke ? 0.5 : 3.0;
    BakedClip clip;
    const double bake_seconds =
        bench::median_seconds(1, [&] { clip = must(bake_wind_clip(tree, wind), "bake wind"); });
    double binding_seconds = 0.0;
    std::optional<Binding> binding;
    binding_seconds = bench::median_seconds(
        smoke ? 1 : 3, [&] { binding.emplace(must(build_wind_clip_binding(tree, wind), "bind")); });
    std::printf(
        "wind clip (strong): %.0f s at %.0f fps = %llu frames, %llu cage vertices; bake %.3f s, "
        "binding rebuild %.3f s (%.3f × the bake)\n",
        wind.duration_seconds, wind.fps, static_cast<unsigned long long>(clip.frame_count),
        static_cast<unsigned long long>(clip.control_count), bake_seconds, binding_seconds,
        binding_seconds / bake_seconds);
    const Binding* bound = &*binding;
    const GltfEncoding keys = GltfEncoding::keyframes, cage = GltfEncoding::cage;
    const Measured keyframes =
        export_median(tree, clip, nullptr, path, options_of(keys, true, true), repeats);
    const Measured keyframes_bare =
        export_median(tree, clip, nullptr, path, options_of(keys, false, true), repeats);
    const Measured cage_default =
        export_median(tree, clip, bound, path, options_of(cage, true, true), repeats);
    const Measured cage_bare =
        export_median(tree, clip, bound, path, options_of(cage, false, true), repeats);
    const Measured cage_float =
        export_median(tree, clip, bound, path, options_of(cage, true, false), repeats);
    const Measured cage_projected =
        export_median(tree, clip, nullptr, path, options_of(cage, false, true), repeats);
    print_export("keyframes", keyframes, bake_seconds);
    print_export("keyframes, no normals", keyframes_bare, bake_seconds);
    print_export("cage (binding)", cage_default, bake_seconds);
    print_export("cage (binding), no normals", cage_bare, bake_seconds);
    print_export("cage (binding), float targets", cage_float, bake_seconds);
    print_export("cage (no binding), no normals", cage_projected, bake_seconds);
    auto ratio = [](const Measured& a, const Measured& b) {
        return static_cast<double>(a.report.bytes) / static_cast<double>(b.report.bytes);
    };
    auto verdict = [](bool met) { return met ? "met" : "missed"; };
    const double default_ratio = ratio(cage_default, keyframes);
    const double bare_ratio = ratio(cage_bare, keyframes_bare);
    const double cross_ratio = ratio(cage_bare, keyframes);
    std::printf(
        "  cage / keyframes size: %.4f with normals (goal ≤ 0.10: %s), %.4f both without normals "
        "(%s), %.4f cage without / keyframes with normals (%s)\n",
        default_ratio, verdict(default_ratio <= 0.10), bare_ratio, verdict(bare_ratio <= 0.10),
        cross_ratio, verdict(cross_ratio <= 0.10));
    std::printf(
        "  cage error %.2e × height (goal ≤ 1e-4: %s); cage export %.3f s beyond the bake, %.3f × "
        "the bake (goal ≤ 1 s: %s); without normals %.3f s (%s)\n",
        cage_default.report.max_error_relative,
        verdict(cage_default.report.max_error_relative <= 1e-4 &&
                cage_bare.report.max_error_relative <= 1e-4),
        cage_default.median_seconds, cage_default.median_seconds / bake_seconds,
        verdict(cage_default.median_seconds <= 1.0), cage_bare.median_seconds,
        verdict(cage_bare.median_seconds <= 1.0));

    // Growth: the positions basis (growth is not linear in the controls).
    GrowthClipSettings growth;
    growth.growth.growth_seconds = smoke ? 1.0f : 10.0f;
    growth.settle_seconds = smoke ? 0.2 : 2.0;
    growth.fps = smoke ? 10.0 : 30.0;
    BakedClip grown;
    const double growth_bake_seconds = bench::median_seconds(
        1, [&] { grown = must(bake_growth_clip(tree, growth), "bake growth"); });
    std::printf("growth clip: %llu frames; bake %.3f s\n",
                static_cast<unsigned long long>(grown.frame_count), growth_bake_seconds);
    print_export("keyframes",
                 export_median(tree, grown, nullptr, path, options_of(keys, true, true), 1),
                 growth_bake_seconds);
    print_export("cage", export_median(tree, grown, nullptr, path, options_of(cage, true, true), 1),
                 growth_bake_seconds);
    std::printf("load average at end: %s\n", load_average().c_str());
    std::error_code ignored;
    std::filesystem::remove_all(folder, ignored);
    return 0;
}
