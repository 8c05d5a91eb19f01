// The timeline and baked clips: frames are sim → controls → deformer (→ growth), a bake writes
// and reads back bit for bit, corrupt files and bad parameters are refused with a message that
// names what is wrong.

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <vector>

#include "test_support.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/timeline.hpp"

namespace treecage {
namespace {

WindClipSettings short_wind_clip() {
    WindClipSettings s;
    s.duration_seconds = 1.0;
    s.fps = 30.0;
    s.warmup_seconds = 1.0;
    s.wind = WindSettings::strong();
    s.threads = 1;
    return s;
}

std::string message_of(const Result<BakedClip>& clip) {
    return clip ? std::string("(no error)") : clip.error().message;
}

TEST(Timeline, AWindBakeHoldsEveryFrameAndItsControls) {
    const TreeModel model = test::small_tree();
    std::vector<BakeProgress> progress;
    const Result<BakedClip> clip = bake_wind_clip(
        model, short_wind_clip(), [&](const BakeProgress& p) { progress.push_back(p); });
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    EXPECT_EQ(clip->kind, ClipKind::wind);
    EXPECT_EQ(clip->frame_count, 30u);
    EXPECT_EQ(clip->vertex_count, model.mesh.vertex_count());
    EXPECT_DOUBLE_EQ(clip->start_time, 1.0);
    EXPECT_TRUE(clip->has_normals());
    EXPECT_TRUE(validate_baked_clip(*clip, "clip").ok());

    // Progress after every frame, in order.
    ASSERT_EQ(progress.size(), 30u);
    for (std::size_t i = 0; i < progress.size(); ++i) {
        EXPECT_EQ(progress[i].frames_done, i + 1);
        EXPECT_EQ(progress[i].frame_count, 30u);
    }
    // The timing summary adds up.
    EXPECT_GT(clip->timings.sim_seconds, 0.0);
    EXPECT_GT(clip->timings.deform_seconds, 0.0);
    EXPECT_GE(
        clip->timings.total_seconds,
        clip->timings.sim_seconds + clip->timings.deform_seconds + clip->timings.setup_seconds);

    // Each frame's positions are the deformer's output for that frame's controls, and the
    // tree moves from frame to frame.
    TimelineSettings settings;
    settings.wind = WindSettings::strong();
    settings.threads = 1;
    Result<Timeline> timeline = Timeline::create(model, settings);
    ASSERT_TRUE(timeline.ok());
    std::vector<float> positions(3 * model.mesh.vertex_count());
    double moved = 0.0;
    for (std::size_t f = 0; f < clip->frame_count; ++f) {
        DeformJob job{&timeline->binding(), clip->frame_controls(f), positions, {}, 1};
        ASSERT_TRUE(job.Run().ok());
        const std::span<const float> baked = clip->frame_positions(f);
        for (std::size_t i = 0; i < positions.size(); ++i)
            ASSERT_FLOAT_EQ(positions[i], baked[i]) << "frame " << f;
        if (f == 0) continue;
        for (std::size_t i = 0; i < positions.size(); ++i)
            moved = std::max(moved, double(std::abs(baked[i] - clip->frame_positions(f - 1)[i])));
    }
    EXPECT_GT(moved, 1e-5);
}

TEST(Timeline, AWindBakeHandsOutTheBindingItDeformedWith) {
    const TreeModel model = test::small_tree();
    WindClipSettings settings = short_wind_clip();
    settings.global_weight = 0.35f;  // not the default: the binding must be the bake's own
    settings.rig.segments = 2;
    std::unique_ptr<Binding> binding;
    const Result<BakedClip> clip = bake_wind_clip(model, settings, {}, nullptr, &binding);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    ASSERT_NE(binding, nullptr);
    EXPECT_EQ(binding->vertex_count(), model.mesh.vertex_count());
    EXPECT_EQ(3 * binding->control_count(), clip->frame_controls(0).size());
    // The clip's positions are exactly this binding's deformation of the clip's controls.
    std::vector<float> positions(3 * model.mesh.vertex_count());
    for (std::size_t f : {std::size_t{0}, clip->frame_count - 1}) {
        DeformJob job{binding.get(), clip->frame_controls(f), positions, {}, 1};
        ASSERT_TRUE(job.Run().ok());
        const std::span<const float> baked = clip->frame_positions(f);
        for (std::size_t i = 0; i < positions.size(); ++i)
            ASSERT_EQ(positions[i], baked[i]) << "frame " << f << ", float " << i;
    }
    // And the same as the one rebuilt from the settings.
    Result<Binding> rebuilt = build_wind_clip_binding(model, settings);
    ASSERT_TRUE(rebuilt.ok());
    EXPECT_EQ(rebuilt->control_count(), binding->control_count());
    EXPECT_EQ(rebuilt->frame_traffic_bytes(false), binding->frame_traffic_bytes(false));
}

TEST(Timeline, ALiveTimelineGivesTheBakedFrames) {
    const TreeModel model = test::small_tree();
    const WindClipSettings s = short_wind_clip();
    const Result<BakedClip> clip = bake_wind_clip(model, s);
    ASSERT_TRUE(clip.ok());
    TimelineSettings settings;
    settings.wind = s.wind;
    settings.threads = 1;
    Result<Timeline> timeline = Timeline::create(model, settings);
    ASSERT_TRUE(timeline.ok());
    ASSERT_TRUE(timeline->simulate_to(s.warmup_seconds).ok());
    for (std::size_t f = 0; f < clip->frame_count; ++f) {
        ASSERT_TRUE(timeline->advance_to(s.warmup_seconds + double(f) / s.fps).ok());
        const std::span<const float> baked = clip->frame_positions(f);
        ASSERT_EQ(std::memcmp(timeline->positions().data(), baked.data(), baked.size_bytes()), 0);
    }
}

TEST(Timeline, BakedFilesRoundTripBitForBit) {
    test::ScratchDir dir("timeline-roundtrip");
    const Result<BakedClip> clip = bake_wind_clip(test::small_tree(), short_wind_clip());
    ASSERT_TRUE(clip.ok());
    const std::string path = dir.file("wind.tcclip");
    ASSERT_TRUE(write_baked_clip(*clip, path).ok());
    const Result<BakedClip> read = read_baked_clip(path);
    ASSERT_TRUE(read.ok()) << read.error().message;
    EXPECT_EQ(read->kind, clip->kind);
    EXPECT_EQ(read->fps, clip->fps);
    EXPECT_EQ(read->start_time, clip->start_time);
    EXPECT_EQ(read->frame_count, clip->frame_count);
    EXPECT_EQ(read->vertex_count, clip->vertex_count);
    EXPECT_EQ(read->control_count, clip->control_count);
    for (const auto& [a, b] :
         {std::pair{&read->positions, &clip->positions}, std::pair{&read->normals, &clip->normals},
          std::pair{&read->controls, &clip->controls},
          std::pair{&read->cage_positions, &clip->cage_positions}}) {
        ASSERT_EQ(a->size(), b->size());
        EXPECT_EQ(std::memcmp(a->data(), b->data(), a->size() * sizeof(float)), 0);
    }
    // The file is exactly the documented size: 72-byte header plus the arrays.
    EXPECT_EQ(
        std::filesystem::file_size(path),
        72 + baked_clip_bytes(clip->frame_count, clip->vertex_count, clip->control_count, true));
    // And without normals.
    BakedClip bare = *clip;
    bare.normals.clear();
    ASSERT_TRUE(write_baked_clip(bare, dir.file("bare.tcclip")).ok());
    const Result<BakedClip> bare_read = read_baked_clip(dir.file("bare.tcclip"));
    ASSERT_TRUE(bare_read.ok());
    EXPECT_FALSE(bare_read->has_normals());
}

TEST(Timeline, CorruptOrForeignFilesAreRefused) {
    test::ScratchDir dir("timeline-corrupt");
    const Result<BakedClip> clip = bake_wind_clip(test::small_tree(), short_wind_clip());
    ASSERT_TRUE(clip.ok());
    const std::string good = dir.file("good.tcclip");
    ASSERT_TRUE(write_baked_clip(*clip, good).ok());
    std::vector<char> bytes(std::filesystem::file_size(good));
    std::ifstream(good, std::ios::binary).read(bytes.data(), std::streamsize(bytes.size()));
    auto refused = [&](std::vector<char> changed, const char* expected) {
        const std::string path = dir.file("bad.tcclip");
        std::ofstream(path, std::ios::binary | std::ios::trunc)
            .write(changed.data(), std::streamsize(changed.size()));
        const Result<BakedClip> read = read_baked_clip(path);
        EXPECT_FALSE(read.ok()) << expected;
        if (!read.ok()) {
            EXPECT_NE(read.error().message.find(expected), std::string::npos)
                << read.error().message;
        }
    };
    std::vector<char> b = bytes;
    b[0] = 'X';
    refused(b, "magic");
    b = bytes;
    b[8] = 2;  // version
    refused(b, "version");
    b = bytes;
    b[16] = 7;  // kind
    refused(b, "kind");
    b = bytes;
    b[24] += 1;  // frame count no longer matches the size
    refused(b, "truncated or corrupt");
    b = bytes;
    std::memset(b.data() + 24, 0xff, 8);  // absurd frame count
    refused(b, "frame count");
    b = bytes;
    const double zero = 0.0;
    std::memcpy(b.data() + 48, &zero, 8);  // fps
    refused(b, "fps");
    b = bytes;
    b[1000] ^= 0x10;  // one bit of the payload
    refused(b, "checksum");
    b.assign(bytes.begin(), bytes.end() - 8);
    refused(b, "truncated or corrupt");
    b.assign(bytes.begin(), bytes.begin() + 40);
    refused(b, "shorter than");
    EXPECT_FALSE(read_baked_clip(dir.file("missing.tcclip")).ok());
}

TEST(Timeline, WritingIntoAMissingFolderFailsAndLeavesNothing) {
    test::ScratchDir dir("timeline-missing");
    const Result<BakedClip> clip = bake_wind_clip(test::small_tree(), short_wind_clip());
    ASSERT_TRUE(clip.ok());
    const std::string path = dir.file("no/such/folder/clip.tcclip");
    const Status written = write_baked_clip(*clip, path);
    ASSERT_FALSE(written.ok());
    EXPECT_NE(written.error().message.find("clip.tcclip"), std::string::npos);
    EXPECT_FALSE(std::filesystem::exists(path));
    // A clip whose arrays disagree with its counts is not written either.
    BakedClip broken = *clip;
    broken.positions.pop_back();
    EXPECT_FALSE(write_baked_clip(broken, dir.file("broken.tcclip")).ok());
    EXPECT_FALSE(std::filesystem::exists(dir.file("broken.tcclip")));
}

TEST(Timeline, BadParametersAreRefusedByName) {
    const TreeModel model = test::small_tree();
    auto expect = [&](WindClipSettings s, const char* name) {
        const Result<BakedClip> clip = bake_wind_clip(model, s);
        EXPECT_FALSE(clip.ok()) << name;
        EXPECT_NE(message_of(clip).find(name), std::string::npos) << message_of(clip);
    };
    for (double fps : {0.0, -30.0, std::nan(""), 1e6}) {
        WindClipSettings s = short_wind_clip();
        s.fps = fps;
        expect(s, "fps");
    }
    for (double duration :
         {0.0, -1.0, std::nan(""), 25.0 * 3600.0, std::numeric_limits<double>::infinity()}) {
        WindClipSettings s = short_wind_clip();
        s.duration_seconds = duration;
        expect(s, "duration_seconds");
    }
    WindClipSettings s = short_wind_clip();
    s.warmup_seconds = -1.0;
    expect(s, "warmup_seconds");
    s = short_wind_clip();
    s.duration_seconds = 23.0 * 3600.0;  // a day at 1000 fps cannot be held in memory
    s.fps = 1000.0;
    expect(s, "max_clip_bytes");
    s = short_wind_clip();
    s.max_clip_bytes = 1000;
    expect(s, "max_clip_bytes");
    s = short_wind_clip();
    s.wind.mean_speed = -3.0f;
    expect(s, "wind.mean_speed");
    s = short_wind_clip();
    s.springs.elastic_modulus = 0.0f;
    expect(s, "springs.elastic_modulus");
    s = short_wind_clip();
    s.springs.damping_ratio = std::nanf("");
    expect(s, "springs.damping_ratio");
    s = short_wind_clip();
    s.global_weight = 1.5f;
    expect(s, "global_weight");
    s = short_wind_clip();
    s.rig.depth = 0;
    expect(s, "depth");

    auto expect_growth = [&](GrowthClipSettings g, const char* name) {
        const Result<BakedClip> clip = bake_growth_clip(model, g);
        EXPECT_FALSE(clip.ok()) << name;
        EXPECT_NE(message_of(clip).find(name), std::string::npos) << message_of(clip);
    };
    GrowthClipSettings g;
    g.fps = 0.0;
    expect_growth(g, "fps");
    g = {};
    g.growth.growth_seconds = std::nanf("");
    expect_growth(g, "growth.growth_seconds");
    g = {};
    g.settle_seconds = -2.0;
    expect_growth(g, "settle_seconds");
    g = {};
    g.growth.steepness = -1.0f;
    expect_growth(g, "growth.steepness");
}

TEST(Timeline, AGrowthBakeGoesFromAStubToTheRestTree) {
    const TreeModel model = test::small_tree();
    GrowthClipSettings s;
    s.growth.growth_seconds = 4.0f;
    s.growth.sag = false;
    s.settle_seconds = 0.5;
    s.fps = 20.0;
    s.threads = 1;
    const Result<BakedClip> clip = bake_growth_clip(model, s);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    EXPECT_EQ(clip->kind, ClipKind::growth);
    EXPECT_EQ(clip->frame_count, 91u);  // 0 … 4.5 s at 20 fps
    const float height = tree_height(model);
    // First frame: nothing above the trunk stub.
    const std::span<const float> first = clip->frame_positions(0);
    float top = -1e30f;
    for (std::size_t v = 0; v < clip->vertex_count; ++v)
        top = std::max(top, first[3 * v + 1]);
    EXPECT_LT(top, 0.1f * height);
    // Last frame: the rest tree (calm air, no sag: the springs never moved).
    const std::span<const float> last = clip->frame_positions(clip->frame_count - 1);
    for (std::size_t v = 0; v < clip->vertex_count; ++v)
        for (int i = 0; i < 3; ++i)
            ASSERT_NEAR(last[3 * v + i], model.mesh.positions[v][i], 1e-5f * height);
    EXPECT_TRUE(validate_baked_clip(*clip, "growth clip").ok());
}

TEST(Timeline, GrowingBranchesSagAndSettle) {
    const TreeModel model = test::small_tree();
    GrowthClipSettings s;
    s.growth.growth_seconds = 6.0f;
    s.settle_seconds = 30.0;
    s.fps = 10.0;
    s.threads = 1;
    const Result<BakedClip> clip = bake_growth_clip(model, s);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    // While growing, the springs move (sag); 30 s after the growth ends they are back at rest.
    float peak = 0.0f;
    for (float c : clip->controls)
        peak = std::max(peak, std::abs(c));
    EXPECT_GT(peak, 1e-4f);
    const std::span<const float> last = clip->frame_controls(clip->frame_count - 1);
    for (float c : last)
        EXPECT_LT(std::abs(c), 1e-5f * tree_height(model));
}

TEST(Timeline, WindPlaysOverGrowth) {
    const TreeModel model = test::small_tree();
    GrowthClipSettings s;
    s.growth.growth_seconds = 4.0f;
    s.settle_seconds = 2.0;
    s.fps = 15.0;
    s.wind = WindSettings::strong();
    s.threads = 1;
    const Result<BakedClip> clip = bake_growth_clip(model, s);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    EXPECT_TRUE(validate_baked_clip(*clip, "growth in wind").ok());
    // Once grown, the tree keeps moving in the wind: the last frames differ from the rest pose
    // and from each other.
    const std::span<const float> last = clip->frame_positions(clip->frame_count - 1);
    const std::span<const float> before = clip->frame_positions(clip->frame_count - 2);
    double from_rest = 0.0, between = 0.0;
    for (std::size_t v = 0; v < clip->vertex_count; ++v)
        for (int i = 0; i < 3; ++i) {
            from_rest =
                std::max(from_rest, double(std::abs(last[3 * v + i] - model.mesh.positions[v][i])));
            between = std::max(between, double(std::abs(last[3 * v + i] - before[3 * v + i])));
        }
    EXPECT_GT(from_rest, 1e-4);
    EXPECT_GT(between, 1e-6);
    // And the first frame is still the stub: the wind does not blow unborn branches out.
    const std::span<const float> first = clip->frame_positions(0);
    float top = -1e30f;
    for (std::size_t v = 0; v < clip->vertex_count; ++v)
        top = std::max(top, first[3 * v + 1]);
    EXPECT_LT(top, 0.1f * tree_height(model));
}

}  // namespace
}  // namespace treecage
