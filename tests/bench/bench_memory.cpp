// bench_memory: resident memory of the million-vertex tree (apple preset at detail 10.5,
// ≈ 1.25M vertices): peak RSS (VmHWM) after generating it, after rigging and binding it
// (Timeline::create), and during a wind bake, each also as bytes per mesh vertex and, for the
// bake, net of the clip's own arrays. Then the leak checks: the heap's bytes in use (glibc
// mallinfo2) and VmRSS across a long live run (Timeline::advance_to, frame after frame) must not
// grow, and two bakes of different lengths must differ in peak by their clips' sizes only.
// Exit code 1 when a check fails. --smoke: detail 0.5, short runs.
//
// VmHWM is reset between stages by writing 5 to /proc/self/clear_refs (Linux ≥ 4.0), so each
// stage's peak is its own.

#include <malloc.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>

#include "benchmark_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/timeline.hpp"

namespace {

using namespace treecage;
using bench::load_average;

constexpr double mib = 1024.0 * 1024.0;

// A "VmXXX:  1234 kB" line of /proc/self/status, in bytes (0 if absent).
double status_bytes(const char* field) {
    std::ifstream in("/proc/self/status");
    std::string line;
    const std::size_t n = std::strlen(field);
    while (std::getline(in, line))
        if (line.compare(0, n, field) == 0 && line.size() > n && line[n] == ':')
            return 1024.0 * std::stod(line.substr(n + 1));
    return 0.0;
}
double peak_rss() {
    return status_bytes("VmHWM");
}
double rss() {
    return status_bytes("VmRSS");
}
double heap_in_use() {
    return static_cast<double>(mallinfo2().uordblks);
}

// Starts a new peak: VmHWM becomes the current VmRSS.
void reset_peak() {
    std::ofstream("/proc/self/clear_refs") << "5";
    malloc_trim(0);
}

WindClipSettings clip_settings(double seconds) {
    WindClipSettings settings;
    settings.duration_seconds = seconds;
    settings.fps = 30.0;
    settings.warmup_seconds = 0.5;
    settings.wind = WindSettings::strong();
    return settings;
}

// Peak RSS of one bake over the RSS before it, and the clip's own array bytes.
struct BakePeak {
    double peak_over_start = 0.0;
    double clip_bytes = 0.0;
    bool ok = false;
};

BakePeak bake_peak(const TreeModel& tree, double seconds) {
    reset_peak();
    const double start = rss();
    BakePeak out;
    Result<BakedClip> clip = bake_wind_clip(tree, clip_settings(seconds));
    if (!clip) {
        std::fprintf(stderr, "bake: %s\n", clip.error().message.c_str());
        return out;
    }
    out.peak_over_start = peak_rss() - start;
    out.clip_bytes = static_cast<double>(baked_clip_bytes(
        clip->frame_count, clip->vertex_count, clip->control_count, clip->has_normals()));
    out.ok = true;
    return out;
}

}  // namespace

int main(int argc, char** argv) {
    const bool smoke = bench::smoke_mode(argc, argv);
    std::printf("bench_memory%s\nload average at start: %s\n", smoke ? " (smoke)" : "",
                load_average().c_str());
    bool pass = true;
    auto check = [&pass](bool condition, const char* what) {
        if (!condition) {
            std::printf("FAILED: %s\n", what);
            pass = false;
        }
    };

    // ---- The tree.
    const double base = rss();
    reset_peak();
    GenerateOptions options;
    options.detail = smoke ? 0.5f : 10.5f;
    Result<TreeModel> tree = generate_tree(preset_parameters("apple").value(), options);
    if (!tree) {
        std::fprintf(stderr, "%s\n", tree.error().message.c_str());
        return 1;
    }
    const double vertices = static_cast<double>(tree->mesh.vertex_count());
    bench::report("mesh vertices", vertices, "");
    bench::report("RSS before the tree", base / mib, "MiB");
    bench::report("peak RSS, generate", peak_rss() / mib, "MiB");
    const double tree_rss = rss();
    bench::report("RSS with the tree", tree_rss / mib, "MiB");
    bench::report("  per vertex", (tree_rss - base) / vertices, "B");

    // ---- Rig + binding + spring model (the live timeline), then a long live run.
    {
        reset_peak();
        TimelineSettings settings;
        settings.wind = WindSettings::strong();
        Result<Timeline> timeline = Timeline::create(*tree, settings);
        if (!timeline) {
            std::fprintf(stderr, "%s\n", timeline.error().message.c_str());
            return 1;
        }
        const double bound_peak = peak_rss();
        bench::report("peak RSS, rig + binding", bound_peak / mib, "MiB");
        bench::report("  over the tree, per vertex", (bound_peak - tree_rss) / vertices, "B");
        bench::report("RSS with the timeline", rss() / mib, "MiB");

        const int warm = 10, frames = smoke ? 200 : 600;
        double t = 0.0;
        for (int f = 0; f < warm; ++f)
            (void)timeline->advance_to(t += 1.0 / 60.0);
        const double heap_before = heap_in_use(), rss_before = rss();
        for (int f = 0; f < frames; ++f) {
            if (Status s = timeline->advance_to(t += 1.0 / 60.0); !s) {
                std::fprintf(stderr, "%s\n", s.error().message.c_str());
                return 1;
            }
        }
        const double heap_growth = heap_in_use() - heap_before, rss_growth = rss() - rss_before;
        std::printf("live run: %d frames at 60 fps (%.0f s simulated)\n", frames, frames / 60.0);
        bench::report("  heap in use, growth", heap_growth, "B");
        bench::report("  heap growth per frame", heap_growth / frames, "B");
        bench::report("  RSS growth", rss_growth / mib, "MiB");
        check(heap_growth == 0.0, "the heap grew during the live run (a per-frame leak)");
        // RSS may move by allocator or kernel bookkeeping, not by a per-frame leak of even
        // 16 bytes a frame over a million-vertex tree's arrays.
        check(rss_growth < 4.0 * mib, "RSS grew by 4 MiB or more during the live run");
    }
    malloc_trim(0);

    // ---- Bakes: peak over the start, net of the clip; a longer bake costs its clip only.
    const double short_seconds = smoke ? 0.2 : 1.0, long_seconds = smoke ? 0.6 : 2.0;
    const BakePeak short_bake = bake_peak(*tree, short_seconds);
    const BakePeak long_bake = bake_peak(*tree, long_seconds);
    if (!short_bake.ok || !long_bake.ok) return 1;
    for (const auto& [name, bake] :
         {std::pair{"short", short_bake}, std::pair{"long", long_bake}}) {
        std::printf("bake %s: %.1f s at 30 fps\n", name,
                    name[0] == 's' ? short_seconds : long_seconds);
        bench::report("  clip arrays", bake.clip_bytes / mib, "MiB");
        bench::report("  peak RSS over the start", bake.peak_over_start / mib, "MiB");
        bench::report("  peak net of the clip", (bake.peak_over_start - bake.clip_bytes) / mib,
                      "MiB");
        bench::report("  peak / clip", bake.peak_over_start / bake.clip_bytes, "x");
    }
    const double extra = (long_bake.peak_over_start - short_bake.peak_over_start) -
                         (long_bake.clip_bytes - short_bake.clip_bytes);
    bench::report("longer bake: peak growth beyond its clip", extra / mib, "MiB");
    bench::report("  per extra frame", extra / ((long_seconds - short_seconds) * 30.0), "B");
    // The bake's working set (rig, binding, timeline) is the same for both; only the clip grows.
    check(extra < 0.02 * (long_bake.clip_bytes - short_bake.clip_bytes) + 8.0 * mib,
          "a longer bake grew beyond its clip's size (a per-frame leak)");
    std::printf("load average at end: %s\n%s\n", load_average().c_str(), pass ? "PASS" : "FAIL");
    return pass ? 0 : 1;
}
