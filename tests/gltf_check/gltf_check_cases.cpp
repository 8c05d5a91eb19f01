// gltf_check_cases: writes the animated glTF exports that check_gltf.mjs checks with the Khronos
// validator and three.js, and, for each, the engine's own positions at the sample times:
//   the static pose: the rest tree;
//   at a key: the baked frame;
//   between keys: keyframes, and cage growth: the linear interpolation of the two frames;
//   cage wind: the engine's deformer run on the linear interpolation of the two frames'
//   controls (positions are linear in the controls, so the cage encoding must match it).
// Every preset × clip kind (wind, growth) × encoding (keyframes, cage), as .glb, and a few as
// .gltf + .bin; plus a one-frame clip. Usage: gltf_check_cases <output folder>; writes
// <folder>/manifest.json.

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <glm/common.hpp>
#include <nlohmann/json.hpp>

#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/gltf_animation.hpp"
#include "treecage/engine/timeline.hpp"

namespace {

using namespace treecage;
using nlohmann::json;

[[noreturn]] void die(const std::string& what, const std::string& message) {
    std::fprintf(stderr, "gltf_check_cases: %s: %s\n", what.c_str(), message.c_str());
    std::exit(1);
}

template <class T>
T must(Result<T> result, const std::string& what) {
    if (!result) die(what, result.error().message);
    return std::move(result).value();
}

double height_of(const Mesh& mesh) {
    float lower = mesh.positions.front().y, upper = lower;
    for (const glm::vec3& p : mesh.positions) {
        lower = std::min(lower, p.y);
        upper = std::max(upper, p.y);
    }
    return static_cast<double>(upper) - static_cast<double>(lower);
}

struct Sample {
    bool rest = false;
    std::size_t frame = 0;  // the key before the time
    double fraction = 0.0;  // towards the next key
};

// The static pose, the first and last keys, and keys and in-between times through the clip.
std::vector<Sample> samples_of(std::size_t frames) {
    std::vector<Sample> samples = {{true, 0, 0.0}, {false, 0, 0.0}};
    if (frames == 1) return samples;
    for (std::size_t f : {std::size_t{0}, frames / 3, frames / 2, frames - 2}) {
        samples.push_back({false, f, 0.25});
        samples.push_back({false, f, 0.5});
        samples.push_back({false, f + 1, 0.0});
    }
    samples.push_back({false, frames - 1, 0.0});
    auto at = [](const Sample& s) { return static_cast<double>(s.frame) + s.fraction; };
    std::sort(samples.begin() + 1, samples.end(),
              [&](const Sample& a, const Sample& b) { return at(a) < at(b); });
    // Once unique: three.js holds a finished clip only until the next setTime().
    samples.erase(std::unique(samples.begin() + 1, samples.end(),
                              [&](const Sample& a, const Sample& b) { return at(a) == at(b); }),
                  samples.end());
    return samples;
}

// The engine's positions at a sample (see the file comment).
void expected_positions(const TreeModel& tree, const BakedClip& clip, const Binding* binding,
                        GltfEncoding encoding, const Sample& sample, std::vector<float>& out) {
    const std::size_t n = 3 * clip.vertex_count;
    out.resize(n);
    if (sample.rest) {
        for (std::size_t v = 0; v < clip.vertex_count; ++v)
            for (int k = 0; k < 3; ++k)
                out[3 * v + k] = tree.mesh.positions[v][k];
        return;
    }
    const auto a = clip.frame_positions(sample.frame);
    if (sample.fraction == 0.0) {
        std::copy(a.begin(), a.end(), out.begin());
        return;
    }
    if (encoding == GltfEncoding::cage && clip.kind == ClipKind::wind) {
        const auto ca = clip.frame_controls(sample.frame);
        const auto cb = clip.frame_controls(sample.frame + 1);
        std::vector<float> controls(ca.size());
        for (std::size_t i = 0; i < ca.size(); ++i)
            controls[i] =
                static_cast<float>((1.0 - sample.fraction) * ca[i] + sample.fraction * cb[i]);
        DeformJob job;
        job.binding = binding;
        job.controls = controls;
        job.positions = out;
        if (Status s = job.Run(); !s) die("deform", s.error().message);
        return;
    }
    const auto b = clip.frame_positions(sample.frame + 1);
    for (std::size_t i = 0; i < n; ++i)
        out[i] = static_cast<float>((1.0 - sample.fraction) * a[i] + sample.fraction * b[i]);
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: gltf_check_cases <output folder>\n");
        return 2;
    }
    const std::filesystem::path folder = std::filesystem::absolute(argv[1]);
    std::filesystem::create_directories(folder);
    json cases = json::array();
    for (const char* preset_name : {"apple", "birch"}) {
        const std::string preset = preset_name;
        GenerateOptions generate;
        generate.detail = 0.1f;  // the coarsest tessellation: every branch, few vertices
        const TreeModel tree =
            must(generate_tree(must(preset_parameters(preset), preset), generate),
                 preset + ": generate");
        WindClipSettings wind;
        wind.duration_seconds = 2.0;  // 40 frames: enough for the SVD to truncate
        wind.fps = 20.0;
        wind.warmup_seconds = 0.5;
        wind.wind = WindSettings::storm();  // large motion: the cage modes have work to do
        GrowthClipSettings growth;
        growth.growth.growth_seconds = 1.0f;
        growth.settle_seconds = 0.2;
        growth.fps = 10.0;
        const BakedClip wind_clip = must(bake_wind_clip(tree, wind), preset + ": wind");
        const Binding binding = must(build_wind_clip_binding(tree, wind), preset + ": binding");
        const BakedClip growth_clip = must(bake_growth_clip(tree, growth), preset + ": growth");
        WindClipSettings still = wind;
        still.duration_seconds = 1.0 / still.fps;  // one frame
        const BakedClip one_frame = must(bake_wind_clip(tree, still), preset + ": one frame");

        struct Case {
            const BakedClip* clip;
            const char* kind;
            GltfEncoding encoding;
            const char* extension;
            bool normals = true;   // NORMAL targets as well as POSITION
            bool quantize = true;  // cage: int16 POSITION targets (KHR_mesh_quantization)
            const char* tag = "";  // added to the name
        };
        std::vector<Case> list;
        for (GltfEncoding encoding : {GltfEncoding::keyframes, GltfEncoding::cage}) {
            list.push_back({&wind_clip, "wind", encoding, ".glb"});
            list.push_back({&growth_clip, "growth", encoding, ".glb"});
        }
        if (preset == "apple") {
            list.push_back({&wind_clip, "wind", GltfEncoding::cage, ".gltf"});
            list.push_back({&growth_clip, "growth", GltfEncoding::keyframes, ".gltf"});
            list.push_back({&one_frame, "one-frame", GltfEncoding::keyframes, ".glb"});
            list.push_back({&one_frame, "one-frame", GltfEncoding::cage, ".glb"});
            list.push_back(
                {&wind_clip, "wind", GltfEncoding::cage, ".glb", false, true, "-positions-only"});
            list.push_back({&wind_clip, "wind", GltfEncoding::cage, ".glb", true, false, "-float"});
        }
        for (const Case& c : list) {
            const std::string name = preset + "-" + c.kind + "-" +
                                     std::string(to_string(c.encoding)) + c.tag +
                                     (std::string(c.extension) == ".gltf" ? "-gltf" : "");
            const std::string file = (folder / (name + c.extension)).string();
            GltfAnimationOptions options;
            options.encoding = c.encoding;
            options.normals = c.normals;
            options.quantize = c.quantize;
            const GltfAnimationReport report =
                must(save_animated_gltf(tree, *c.clip, &binding, file, options), name);
            std::printf(
                "%-34s %8zu vertices %4llu frames %4zu targets (%zu int16)  %9llu bytes  max "
                "error %.2e × height  basis %s\n",
                name.c_str(), tree.mesh.vertex_count(),
                static_cast<unsigned long long>(c.clip->frame_count), report.targets,
                report.quantized_targets, static_cast<unsigned long long>(report.bytes),
                report.max_error_relative, report.basis.c_str());

            const std::vector<Sample> samples = samples_of(c.clip->frame_count);
            const std::string expected = (folder / (name + ".expected.f32")).string();
            std::ofstream out(expected, std::ios::binary | std::ios::trunc);
            std::vector<float> positions;
            json times = json::array();
            for (const Sample& sample : samples) {
                expected_positions(tree, *c.clip, &binding, c.encoding, sample, positions);
                out.write(reinterpret_cast<const char*>(positions.data()),
                          static_cast<std::streamsize>(positions.size() * sizeof(float)));
                if (sample.rest)
                    times.push_back({{"time", nullptr}});
                else
                    times.push_back(
                        {{"time",
                          (static_cast<double>(sample.frame) + sample.fraction) / c.clip->fps}});
            }
            if (!out) die(expected, "write failed");
            json nodes =
                json::array({"tree", tree.branches.front().name, tree.branches.back().name});
            cases.push_back({{"name", name},
                             {"file", file},
                             {"tolerance", 1e-4 * height_of(tree.mesh)},
                             {"vertices", tree.mesh.vertex_count()},
                             {"targets", report.targets},
                             {"nodes", nodes},
                             {"normals", c.normals},
                             {"expected", expected},
                             {"samples", times}});
        }
    }
    std::ofstream manifest(folder / "manifest.json", std::ios::trunc);
    manifest << json{{"cases", cases}}.dump(1) << "\n";
    if (!manifest) {
        std::fprintf(stderr, "gltf_check_cases: cannot write %s/manifest.json\n",
                     folder.string().c_str());
        return 1;
    }
    std::printf("wrote %zu cases to %s\n", cases.size(), folder.string().c_str());
    return 0;
}
