// Animated glTF export: the file is read back with an independent GLB/glTF parser (JSON +
// raw float accessors) and played the way the glTF spec says a client plays it (linear
// interpolation of the weights, base + Σ weight · target), then compared with the engine's own
// positions: the baked frames at keys; between keys the interpolated frames (keyframes) or the
// deformer run on interpolated controls (cage). The Khronos validator and three.js check the
// same exports in tests/gltf_check (ctest -L gltf_check).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "test_support.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/gltf_animation.hpp"
#include "treecage/engine/gltf_io.hpp"
#include "treecage/engine/timeline.hpp"
#include "treecage/engine/tree_io.hpp"

namespace treecage {
namespace {

using nlohmann::json;

std::vector<unsigned char> read_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::uint32_t u32(const unsigned char* p) {
    std::uint32_t v;
    std::memcpy(&v, p, 4);
    return v;
}

// A glTF file as the spec defines it, read without tinygltf.
struct GltfFile {
    json document;
    std::vector<unsigned char> bin;

    static GltfFile read(const std::string& path) {
        GltfFile file;
        const std::vector<unsigned char> bytes = read_file(path);
        if (path.ends_with(".glb")) {
            EXPECT_GE(bytes.size(), 28u);
            EXPECT_EQ(std::memcmp(bytes.data(), "glTF", 4), 0);
            EXPECT_EQ(u32(&bytes[4]), 2u);
            EXPECT_EQ(u32(&bytes[8]), bytes.size());
            const std::uint32_t json_length = u32(&bytes[12]);
            EXPECT_EQ(u32(&bytes[16]), 0x4E4F534Au);
            EXPECT_EQ(json_length % 4, 0u);
            file.document = json::parse(bytes.begin() + 20, bytes.begin() + 20 + json_length);
            const std::size_t bin_at = 20 + json_length;
            const std::uint32_t bin_length = u32(&bytes[bin_at]);
            EXPECT_EQ(u32(&bytes[bin_at + 4]), 0x004E4942u);
            EXPECT_EQ(bin_at + 8 + bin_length, bytes.size());
            file.bin.assign(bytes.begin() + static_cast<std::ptrdiff_t>(bin_at + 8), bytes.end());
        } else {
            file.document = json::parse(bytes.begin(), bytes.end());
            const std::string uri = file.document["buffers"][0]["uri"];
            file.bin = read_file((std::filesystem::path(path).parent_path() / uri).string());
        }
        EXPECT_GE(file.bin.size(), file.document["buffers"][0]["byteLength"].get<std::size_t>());
        return file;
    }

    // Accessor `index` as floats: float, or normalized int16 (KHR_mesh_quantization) decoded
    // as the spec says, max(q / 32767, −1); either tightly packed or with the view's byteStride.
    std::vector<float> floats(int index) const {
        const json& accessor = document["accessors"][index];
        const int component = accessor["componentType"];
        const bool quantized = component == 5122;
        EXPECT_TRUE(component == 5126 || quantized) << component;
        if (quantized) {
            EXPECT_TRUE(accessor.value("normalized", false));
            EXPECT_TRUE(requires_extension("KHR_mesh_quantization"));
        }
        const json& view = document["bufferViews"][accessor["bufferView"].get<int>()];
        const std::size_t components = accessor["type"] == "VEC3"   ? 3
                                       : accessor["type"] == "VEC2" ? 2
                                                                    : 1;
        const std::size_t size = quantized ? 2 : 4;
        const std::size_t count = accessor["count"].get<std::size_t>();
        const std::size_t stride = view.value("byteStride", components * size);
        const std::size_t offset =
            view.value("byteOffset", std::size_t{0}) + accessor.value("byteOffset", std::size_t{0});
        EXPECT_GE(stride, components * size);
        if (quantized) {
            EXPECT_EQ(stride % 4, 0u);  // vertex attributes start 4-byte aligned
        }
        const std::size_t span = stride * (count - 1) + components * size;
        EXPECT_LE(offset + span, bin.size());
        EXPECT_LE(span, view["byteLength"].get<std::size_t>());
        std::vector<float> out(count * components);
        for (std::size_t i = 0; i < count; ++i)
            for (std::size_t k = 0; k < components; ++k) {
                const unsigned char* p = bin.data() + offset + stride * i + size * k;
                if (quantized) {
                    std::int16_t q;
                    std::memcpy(&q, p, 2);
                    out[components * i + k] = std::max(static_cast<float>(q) / 32767.0f, -1.0f);
                } else {
                    std::memcpy(&out[components * i + k], p, 4);
                }
            }
        return out;
    }

    bool requires_extension(const std::string& name) const {
        for (const char* list : {"extensionsUsed", "extensionsRequired"}) {
            const json names = document.value(list, json::array());
            if (std::find(names.begin(), names.end(), name) == names.end()) return false;
        }
        return true;
    }
};

// The morph animation of mesh 0, played as the glTF spec says.
struct Player {
    std::vector<float> base;                  // #V×3
    std::vector<std::vector<float>> targets;  // POSITION deltas, #V×3 each
    std::vector<double> static_weights;       // mesh.weights
    std::vector<float> times;
    std::vector<float> keys;  // times × targets

    explicit Player(const GltfFile& file) {
        const json& doc = file.document;
        const json& primitive = doc["meshes"][0]["primitives"][0];
        base = file.floats(primitive["attributes"]["POSITION"]);
        for (const json& target : primitive["targets"])
            targets.push_back(file.floats(target["POSITION"]));
        for (const json& w : doc["meshes"][0].value("weights", json::array()))
            static_weights.push_back(w.get<double>());
        const json& animation = doc["animations"][0];
        const json& sampler = animation["samplers"][0];
        EXPECT_EQ(sampler.value("interpolation", "LINEAR"), "LINEAR");
        times = file.floats(sampler["input"]);
        keys = file.floats(sampler["output"]);
        EXPECT_EQ(keys.size(), times.size() * targets.size());  // keys × targets
    }

    std::vector<double> weights_at(double t) const {
        const std::size_t n = targets.size();
        std::vector<double> w(n);
        std::size_t k = 0;
        while (k + 1 < times.size() && times[k + 1] <= t)
            ++k;
        const double u = k + 1 < times.size() ? (t - times[k]) / (times[k + 1] - times[k]) : 0.0;
        const std::size_t next = std::min(k + 1, times.size() - 1);
        for (std::size_t j = 0; j < n; ++j)
            w[j] = (1.0 - u) * keys[k * n + j] + u * keys[next * n + j];
        return w;
    }

    std::vector<double> positions(const std::vector<double>& w) const {
        std::vector<double> p(base.begin(), base.end());
        for (std::size_t j = 0; j < targets.size(); ++j)
            if (w[j] != 0.0)
                for (std::size_t i = 0; i < p.size(); ++i)
                    p[i] += w[j] * targets[j][i];
        return p;
    }
};

// Largest per-vertex distance between two #V×3 arrays.
template <class A, class B>
double max_distance(const A& a, const B& b) {
    double worst = 0.0;
    for (std::size_t v = 0; 3 * v < a.size(); ++v) {
        const glm::dvec3 d(double(a[3 * v]) - double(b[3 * v]),
                           double(a[3 * v + 1]) - double(b[3 * v + 1]),
                           double(a[3 * v + 2]) - double(b[3 * v + 2]));
        worst = std::max(worst, glm::length(d));
    }
    return worst;
}

double height_of(const Mesh& mesh) {
    float lower = mesh.positions.front().y, upper = lower;
    for (const glm::vec3& p : mesh.positions) {
        lower = std::min(lower, p.y);
        upper = std::max(upper, p.y);
    }
    return double(upper) - double(lower);
}

std::vector<float> lerp(std::span<const float> a, std::span<const float> b, double u) {
    std::vector<float> out(a.size());
    for (std::size_t i = 0; i < a.size(); ++i)
        out[i] = static_cast<float>((1.0 - u) * a[i] + u * b[i]);
    return out;
}

std::vector<float> rest_of(const TreeModel& tree) {
    std::vector<float> out;
    for (const glm::vec3& p : tree.mesh.positions)
        out.insert(out.end(), {p.x, p.y, p.z});
    return out;
}

bool folder_is_empty(const test::ScratchDir& dir) {
    return std::filesystem::is_empty(dir.path());
}

// A small tree in a storm, 3 s at 30 fps (90 frames), and its binding.
struct WindFixture {
    TreeModel tree = test::small_tree();
    WindClipSettings settings;
    BakedClip clip;
    std::optional<Binding> binding;

    WindFixture() {
        settings.duration_seconds = 3.0;
        settings.fps = 30.0;
        settings.warmup_seconds = 1.0;
        settings.wind = WindSettings::storm();
        Result<BakedClip> baked = bake_wind_clip(tree, settings);
        EXPECT_TRUE(baked.ok()) << (baked ? "" : baked.error().message);
        if (baked) clip = std::move(*baked);
        Result<Binding> bound = build_wind_clip_binding(tree, settings);
        EXPECT_TRUE(bound.ok()) << (bound ? "" : bound.error().message);
        if (bound) binding.emplace(std::move(*bound));
    }
};

const WindFixture& wind_fixture() {
    static const WindFixture fixture;
    return fixture;
}

TEST(GltfAnimation, ParsesEncodingNames) {
    EXPECT_EQ(*parse_gltf_encoding("keyframes"), GltfEncoding::keyframes);
    EXPECT_EQ(*parse_gltf_encoding("cage"), GltfEncoding::cage);
    for (GltfEncoding e : {GltfEncoding::keyframes, GltfEncoding::cage})
        EXPECT_EQ(*parse_gltf_encoding(to_string(e)), e);
    for (const char* bad : {"", "Cage", "keyframe", "svd", "cage "}) {
        const Result<GltfEncoding> parsed = parse_gltf_encoding(bad);
        ASSERT_FALSE(parsed.ok()) << bad;
        EXPECT_NE(parsed.error().message.find("keyframes or cage"), std::string::npos);
    }
}

TEST(GltfAnimation, KeyframesAreExactAtKeysAndLinearBetween) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-keyframes");
    const std::string path = dir.file("wind.glb");
    Result<GltfAnimationReport> report = save_animated_gltf(f.tree, f.clip, nullptr, path);
    ASSERT_TRUE(report.ok()) << report.error().message;
    EXPECT_EQ(report->targets, f.clip.frame_count);
    EXPECT_EQ(report->bytes, std::filesystem::file_size(path));
    EXPECT_NEAR(report->duration_seconds, 3.0, 1e-12);
    EXPECT_LT(report->max_error, 1e-6);  // float rounding of base + (frame − base)
    EXPECT_LT(report->max_normal_error, 1e-5);

    const GltfFile file = GltfFile::read(path);
    const Player player(file);
    ASSERT_EQ(player.targets.size(), f.clip.frame_count);
    ASSERT_EQ(player.times.size(), f.clip.frame_count);
    EXPECT_EQ(player.base, rest_of(f.tree));  // the static pose is the rest tree, bit for bit
    EXPECT_EQ(player.static_weights, std::vector<double>(player.targets.size(), 0.0));
    const double height = height_of(f.tree.mesh);
    for (std::size_t k = 0; k + 1 < f.clip.frame_count; ++k) {
        EXPECT_NEAR(player.times[k], static_cast<double>(k) / 30.0, 1e-6);
        for (double u : {0.0, 0.3, 0.5}) {
            const double t = (static_cast<double>(k) + u) / 30.0;
            const std::vector<double> w = player.weights_at(t);
            // Tent weights: at most two non-zero at any time, summing to one.
            EXPECT_LE(std::count_if(w.begin(), w.end(), [](double x) { return x != 0.0; }), 2);
            double sum = 0.0;
            for (double x : w)
                sum += x;
            EXPECT_NEAR(sum, 1.0, 1e-6);
            const std::vector<float> engine =
                lerp(f.clip.frame_positions(k), f.clip.frame_positions(k + 1), u);
            EXPECT_LT(max_distance(player.positions(w), engine), 1e-4 * height) << "t = " << t;
            if (u == 0.0) {
                EXPECT_LT(max_distance(player.positions(w), engine), 1e-6);
            }
        }
    }
}

TEST(GltfAnimation, CageEncodingMatchesTheDeformerAtAnyTime) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-cage");
    const std::string path = dir.file("wind.glb");
    GltfAnimationOptions options;
    options.encoding = GltfEncoding::cage;
    Result<GltfAnimationReport> report =
        save_animated_gltf(f.tree, f.clip, &*f.binding, path, options);
    ASSERT_TRUE(report.ok()) << report.error().message;
    const double height = height_of(f.tree.mesh);
    EXPECT_EQ(report->basis, "controls");
    EXPECT_NEAR(report->height, height, 1e-6);
    EXPECT_LE(report->max_error_relative, 1e-4);
    EXPECT_GE(report->modes, 1u);
    EXPECT_LE(report->modes, report->candidate_modes);
    EXPECT_LE(report->targets, report->modes + 1);   // the modes and at most one offset
    EXPECT_LT(report->targets, f.clip.frame_count);  // it compresses

    const GltfFile file = GltfFile::read(path);
    const Player player(file);
    ASSERT_EQ(player.targets.size(), report->targets);
    EXPECT_EQ(player.base, rest_of(f.tree));
    EXPECT_EQ(player.static_weights, std::vector<double>(player.targets.size(), 0.0));
    for (float w : player.keys) {  // remapped into [0, 1]
        EXPECT_GE(w, 0.0f);
        EXPECT_LE(w, 1.0f);
    }
    // At keys: the bake, and the report's max error is what a client sees.
    double worst = 0.0;
    for (std::size_t k = 0; k < f.clip.frame_count; ++k)
        worst = std::max(worst, max_distance(player.positions(player.weights_at(player.times[k])),
                                             f.clip.frame_positions(k)));
    EXPECT_NEAR(worst, report->max_error, 1e-6 + 1e-3 * report->max_error);
    // Between keys: the deformer on the interpolated controls.
    std::vector<float> deformed(3 * f.clip.vertex_count);
    for (std::size_t k = 0; k + 1 < f.clip.frame_count; k += 7)
        for (double u : {0.25, 0.5, 0.9}) {
            const std::vector<float> controls =
                lerp(f.clip.frame_controls(k), f.clip.frame_controls(k + 1), u);
            DeformJob job;
            job.binding = &*f.binding;
            job.controls = controls;
            job.positions = deformed;
            ASSERT_TRUE(job.Run().ok());
            const double t = (static_cast<double>(k) + u) / 30.0;
            EXPECT_LE(max_distance(player.positions(player.weights_at(t)), deformed), 1e-4 * height)
                << "t = " << t;
        }
}

TEST(GltfAnimation, CageToleranceTradesTargetsForError) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-tolerance");
    std::vector<GltfAnimationReport> reports;
    for (double tolerance : {1e-2, 1e-3, 1e-4, 1e-6, 0.0}) {
        GltfAnimationOptions options;
        options.encoding = GltfEncoding::cage;
        options.tolerance = tolerance;
        Result<GltfAnimationReport> r =
            save_animated_gltf(f.tree, f.clip, &*f.binding, dir.file("wind.glb"), options);
        ASSERT_TRUE(r.ok()) << r.error().message;
        if (tolerance > 0.0) {
            EXPECT_LE(r->max_error_relative, tolerance);
        } else {
            EXPECT_EQ(r->modes, r->candidate_modes);  // every mode
            EXPECT_LT(r->max_error_relative, 1e-6);
        }
        if (!reports.empty()) {
            EXPECT_GE(r->modes, reports.back().modes) << tolerance;
            EXPECT_GE(r->bytes, reports.back().bytes) << tolerance;
        }
        reports.push_back(*r);
    }
    EXPECT_LT(reports.front().modes, reports.back().modes);  // the tolerance matters
}

TEST(GltfAnimation, QuantizedTargetsDecodeWithinTheTolerance) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-quantized");
    const double height = height_of(f.tree.mesh);
    for (double tolerance : {1e-3, 1e-4}) {
        GltfAnimationOptions options;
        options.encoding = GltfEncoding::cage;
        options.tolerance = tolerance;
        options.normals = false;
        const std::string quantized_path = dir.file("quantized.glb");
        const std::string float_path = dir.file("float.glb");
        Result<GltfAnimationReport> quantized =
            save_animated_gltf(f.tree, f.clip, &*f.binding, quantized_path, options);
        options.quantize = false;
        Result<GltfAnimationReport> floats =
            save_animated_gltf(f.tree, f.clip, &*f.binding, float_path, options);
        ASSERT_TRUE(quantized.ok() && floats.ok());
        EXPECT_EQ(floats->quantized_targets, 0u);
        ASSERT_GE(quantized->quantized_targets, 1u) << tolerance;
        EXPECT_LE(quantized->quantized_targets, quantized->targets);
        EXPECT_LE(quantized->max_error_relative, tolerance);

        const GltfFile file = GltfFile::read(quantized_path);
        EXPECT_TRUE(file.requires_extension("KHR_mesh_quantization"));
        EXPECT_FALSE(GltfFile::read(float_path).requires_extension("KHR_mesh_quantization"));
        // Quantized targets: normalized int16, 8 bytes a vertex; their min/max are the raw
        // integers (the validator checks them exactly, three.js scales them by 1/32767).
        std::size_t shorts = 0;
        for (const json& target : file.document["meshes"][0]["primitives"][0]["targets"]) {
            const json& accessor = file.document["accessors"][target["POSITION"].get<int>()];
            if (accessor["componentType"] != 5122) continue;
            ++shorts;
            const json& view = file.document["bufferViews"][accessor["bufferView"].get<int>()];
            EXPECT_EQ(view["byteStride"], 8);
            EXPECT_EQ(view["byteLength"].get<std::size_t>(), 8 * f.clip.vertex_count);
            const std::vector<float> decoded = file.floats(target["POSITION"].get<int>());
            for (int k = 0; k < 3; ++k) {
                float lo = decoded[static_cast<std::size_t>(k)], hi = lo;
                for (std::size_t v = 0; v < f.clip.vertex_count; ++v) {
                    lo = std::min(lo, decoded[3 * v + static_cast<std::size_t>(k)]);
                    hi = std::max(hi, decoded[3 * v + static_cast<std::size_t>(k)]);
                }
                EXPECT_EQ(accessor["min"][k].get<double>(), std::round(lo * 32767.0));
                EXPECT_EQ(accessor["max"][k].get<double>(), std::round(hi * 32767.0));
            }
        }
        EXPECT_EQ(shorts, quantized->quantized_targets);

        // Played as a client plays it: within the tolerance of the bake at every key, and the
        // report's error is what the client sees.
        const Player player(file);
        for (float w : player.keys) {
            EXPECT_GE(w, 0.0f);
            EXPECT_LE(w, 1.0f);
        }
        double worst = 0.0;
        for (std::size_t k = 0; k < f.clip.frame_count; ++k)
            worst =
                std::max(worst, max_distance(player.positions(player.weights_at(player.times[k])),
                                             f.clip.frame_positions(k)));
        EXPECT_LE(worst, tolerance * height);
        EXPECT_NEAR(worst, quantized->max_error, 1e-6 + 1e-3 * quantized->max_error);
        // Smaller data: with as many targets, every int16 target saves 4 bytes a vertex.
        EXPECT_LT(quantized->bytes, floats->bytes);
        if (quantized->targets == floats->targets) {
            auto binary = [](const GltfFile& g) {
                return g.document["buffers"][0]["byteLength"].get<std::size_t>();
            };
            EXPECT_EQ(binary(GltfFile::read(float_path)) - binary(file),
                      4 * f.clip.vertex_count * quantized->quantized_targets);
        }
    }
}

TEST(GltfAnimation, LongClipsMeetTheToleranceAtEveryKey) {
    // Over 96 frames the mode count is searched on a sample of the frames; the export must
    // still hold the tolerance at every key, not only at the sampled ones.
    const TreeModel tree = test::small_tree();
    WindClipSettings settings;
    settings.duration_seconds = 5.0;
    settings.fps = 30.0;
    settings.warmup_seconds = 1.0;
    settings.wind = WindSettings::storm();
    Result<BakedClip> clip = bake_wind_clip(tree, settings);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    ASSERT_EQ(clip->frame_count, 150u);
    const test::ScratchDir dir("gltf-animation-long");
    const double height = height_of(tree.mesh);
    for (bool quantize : {true, false}) {
        GltfAnimationOptions options;
        options.encoding = GltfEncoding::cage;
        options.quantize = quantize;
        const std::string path = dir.file(quantize ? "quantized.glb" : "float.glb");
        Result<GltfAnimationReport> report =
            save_animated_gltf(tree, *clip, nullptr, path, options);
        ASSERT_TRUE(report.ok()) << report.error().message;
        EXPECT_LE(report->max_error_relative, 1e-4);
        const Player player(GltfFile::read(path));
        double worst = 0.0;
        for (std::size_t k = 0; k < clip->frame_count; ++k)
            worst =
                std::max(worst, max_distance(player.positions(player.weights_at(player.times[k])),
                                             clip->frame_positions(k)));
        EXPECT_LE(worst, 1e-4 * height) << quantize;
        EXPECT_NEAR(worst, report->max_error, 1e-6 + 1e-3 * report->max_error);
    }
}

TEST(GltfAnimation, CageWithoutBindingProjectsTheSameModes) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-projected");
    GltfAnimationOptions options;
    options.encoding = GltfEncoding::cage;
    Result<GltfAnimationReport> bound =
        save_animated_gltf(f.tree, f.clip, &*f.binding, dir.file("a.glb"), options);
    Result<GltfAnimationReport> projected =
        save_animated_gltf(f.tree, f.clip, nullptr, dir.file("b.glb"), options);
    ASSERT_TRUE(bound.ok() && projected.ok());
    EXPECT_EQ(projected->basis, "controls");
    EXPECT_EQ(projected->modes, bound->modes);
    EXPECT_LE(projected->max_error_relative, 1e-4);
    // Both are the same modes: the same positions at every key, to float rounding.
    const Player a(GltfFile::read(dir.file("a.glb"))), b(GltfFile::read(dir.file("b.glb")));
    for (std::size_t k = 0; k < f.clip.frame_count; k += 11)
        EXPECT_LT(max_distance(a.positions(a.weights_at(a.times[k])),
                               b.positions(b.weights_at(b.times[k]))),
                  1e-5);
}

TEST(GltfAnimation, GrowthClipInBothEncodings) {
    const TreeModel tree = test::small_tree();
    GrowthClipSettings settings;
    settings.growth.growth_seconds = 1.5f;
    settings.settle_seconds = 0.5;
    settings.fps = 20.0;
    Result<BakedClip> clip = bake_growth_clip(tree, settings);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    const test::ScratchDir dir("gltf-animation-growth");
    const double height = height_of(tree.mesh);
    for (GltfEncoding encoding : {GltfEncoding::keyframes, GltfEncoding::cage}) {
        GltfAnimationOptions options;
        options.encoding = encoding;
        const std::string path = dir.file(std::string(to_string(encoding)) + ".gltf");
        Result<GltfAnimationReport> report =
            save_animated_gltf(tree, *clip, nullptr, path, options);
        ASSERT_TRUE(report.ok()) << report.error().message;
        EXPECT_EQ(report->basis, encoding == GltfEncoding::cage ? "positions" : "keyframes");
        EXPECT_LE(report->max_error_relative, 1e-4);
        std::filesystem::path bin = path;
        bin.replace_extension(".bin");
        EXPECT_EQ(report->bytes,
                  std::filesystem::file_size(path) + std::filesystem::file_size(bin));
        const GltfFile file = GltfFile::read(path);
        EXPECT_EQ(file.document["animations"][0]["name"], "growth");
        const Player player(file);
        // The stub at the first key, the full tree at the last, linear between.
        for (std::size_t k = 0; k + 1 < clip->frame_count; k += 3)
            for (double u : {0.0, 0.5}) {
                const double t = (static_cast<double>(k) + u) / 20.0;
                EXPECT_LE(
                    max_distance(player.positions(player.weights_at(t)),
                                 lerp(clip->frame_positions(k), clip->frame_positions(k + 1), u)),
                    1e-4 * height)
                    << to_string(encoding) << " t = " << t;
            }
    }
}

TEST(GltfAnimation, OurImporterReadsTheRestTreeBack) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-import");
    for (GltfEncoding encoding : {GltfEncoding::keyframes, GltfEncoding::cage}) {
        GltfAnimationOptions options;
        options.encoding = encoding;
        const std::string path = dir.file(std::string(to_string(encoding)) + ".glb");
        ASSERT_TRUE(save_animated_gltf(f.tree, f.clip, &*f.binding, path, options).ok());
        Result<ImportedTree> loaded = load_tree(path);
        ASSERT_TRUE(loaded.ok()) << loaded.error().message;
        EXPECT_EQ(loaded->report.hierarchy_source, HierarchySource::treecage_extras);
        EXPECT_EQ(loaded->model.mesh.positions, f.tree.mesh.positions);
        EXPECT_EQ(loaded->model.mesh.indices, f.tree.mesh.indices);
        EXPECT_EQ(loaded->model.mesh.branch_ids, f.tree.mesh.branch_ids);
        ASSERT_EQ(loaded->model.branches.size(), f.tree.branches.size());
        for (std::size_t b = 0; b < f.tree.branches.size(); ++b)
            EXPECT_EQ(loaded->model.branches[b].name, f.tree.branches[b].name);
    }
}

TEST(GltfAnimation, BadInputIsAClearErrorAndWritesNothing) {
    const WindFixture& f = wind_fixture();
    const test::ScratchDir dir("gltf-animation-bad");
    const std::string path = dir.file("out.glb");
    auto expect_error = [&](const Result<GltfAnimationReport>& r, const std::string& words) {
        ASSERT_FALSE(r.ok()) << words;
        EXPECT_NE(r.error().message.find(words), std::string::npos) << r.error().message;
        EXPECT_TRUE(folder_is_empty(dir)) << words;
    };
    GltfAnimationOptions cage;
    cage.encoding = GltfEncoding::cage;

    BakedClip empty = f.clip;
    empty.frame_count = 0;
    empty.positions.clear();
    empty.normals.clear();
    empty.controls.clear();
    empty.cage_positions.clear();
    for (const GltfAnimationOptions& options : {GltfAnimationOptions{}, cage})
        expect_error(save_animated_gltf(f.tree, empty, nullptr, path, options), "no frames");

    const TreeModel other = test::small_tree();
    TreeModel smaller = other;
    smaller.mesh.positions.pop_back();
    expect_error(save_animated_gltf(smaller, f.clip, nullptr, path), "vertices");

    BakedClip no_normals = f.clip;
    no_normals.normals.clear();
    expect_error(save_animated_gltf(f.tree, no_normals, nullptr, path), "without normals");

    GltfAnimationOptions nan = cage;
    nan.tolerance = std::numeric_limits<double>::quiet_NaN();
    expect_error(save_animated_gltf(f.tree, f.clip, nullptr, path, nan), "tolerance");
    GltfAnimationOptions negative = cage;
    negative.tolerance = -1e-4;
    expect_error(save_animated_gltf(f.tree, f.clip, nullptr, path, negative), "tolerance");

    expect_error(save_animated_gltf(f.tree, f.clip, nullptr, dir.file("out.obj")), ".glb");
    const std::string missing = dir.file("no/such/folder/out.glb");
    expect_error(save_animated_gltf(f.tree, f.clip, nullptr, missing), missing);
    expect_error(save_animated_gltf(f.tree, f.clip, nullptr, dir.file("no/such/out.gltf")),
                 "no/such/");

    // Too large: found from the counts, before the targets are allocated.
    GltfAnimationOptions small = GltfAnimationOptions{};
    small.max_bytes = 100000;
    expect_error(save_animated_gltf(f.tree, f.clip, nullptr, path, small), "limit");
    small.encoding = GltfEncoding::cage;
    small.max_bytes = 1000;
    expect_error(save_animated_gltf(f.tree, f.clip, &*f.binding, path, small), "limit");

    // A binding of another rig.
    WindClipSettings coarse = f.settings;
    coarse.rig.depth = 1;
    Result<Binding> other_binding = build_wind_clip_binding(f.tree, coarse);
    ASSERT_TRUE(other_binding.ok());
    if (other_binding->control_count() != f.clip.control_count)
        expect_error(save_animated_gltf(f.tree, f.clip, &*other_binding, path, cage), "binding");
}

TEST(GltfAnimation, CountsBeyondGltfAreRejectedBeforeAllocating) {
    const std::uint64_t four_billion = std::uint64_t{1} << 32;
    Status s = check_animated_gltf_counts(four_billion, 3, 10, 10, true, ~std::uint64_t{0});
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("32-bit"), std::string::npos) << s.error().message;
    s = check_animated_gltf_counts(1000, 3 * four_billion, 10, 10, true, ~std::uint64_t{0});
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("indices"), std::string::npos) << s.error().message;
    s = check_animated_gltf_counts(1000, 3000, 0, 0, true, ~std::uint64_t{0});
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("no frames"), std::string::npos);
    // 300 keyframe targets of 1M vertices with normals: 7.2 GB, over a .glb's 4 GiB.
    s = check_animated_gltf_counts(1000000, 6000000, 300, 300, true, 0xffffffffu);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("limit"), std::string::npos);
    // Counts whose products overflow 64 bits saturate instead of wrapping to something small.
    EXPECT_FALSE(check_animated_gltf_counts(0xffffffffu, 3, ~std::uint64_t{0} / 2,
                                            ~std::uint64_t{0} / 2, true, ~std::uint64_t{0} - 1)
                     .ok());
    EXPECT_TRUE(check_animated_gltf_counts(35608, 200000, 300, 300, true, 0xffffffffu).ok());
}

}  // namespace
}  // namespace treecage
