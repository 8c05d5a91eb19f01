// `treecage wind` and `treecage grow` as a user meets them: a clip baked, written in the form
// the file name asks for and read back with the counts the options asked for; every bad
// parameter named, exit 2, no file.

#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>

#include "cli_test.hpp"
#include "treecage/engine/baked_clip.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/tree_io.hpp"

namespace treecage {
namespace {

using test::contains;
using test::treecage;

// A small tree keeps every bake here well under a second.
const std::string small_tree = "apple --detail 0.3 --no-leaves --quiet";

TEST(ClipCommands, HelpNamesTheOptions) {
    for (const char* command : {"wind", "grow"}) {
        const test::CommandResult help = treecage(std::string(command) + " --help");
        EXPECT_EQ(help.exit_code, 0) << help.output;
        for (const char* option : {"--seconds", "--fps", "--out", "--wind", "--stiffness"})
            EXPECT_TRUE(contains(help.output, option)) << command << ": " << option;
    }
    EXPECT_TRUE(contains(treecage("wind --help").output, "--wind-speed"));
    EXPECT_TRUE(contains(treecage("wind --help").output, "--gusts"));
}

TEST(ClipCommands, WindBakesTheFramesAskedFor) {
    test::ScratchDir dir("cli-wind");
    const std::string out = dir.file("wind.tcclip");
    const std::string picture = dir.file("wind.png");
    const test::CommandResult baked =
        treecage("wind " + small_tree +
                 " --seconds 1.5 --fps 12 --warmup 0.5 --wind-speed 9 --gusts 0.5 --seed 3 "
                 "--out " +
                 out + " --picture " + picture);
    ASSERT_EQ(baked.exit_code, 0) << baked.output;
    for (const char* line : {"tree:", "wind:", "clip:", "motion:", "timing:", "wrote:"})
        EXPECT_TRUE(contains(baked.output, line)) << line << "\n" << baked.output;
    EXPECT_TRUE(contains(baked.output, "9.0 m/s")) << baked.output;

    const Result<BakedClip> clip = read_baked_clip(out);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    EXPECT_EQ(clip->kind, ClipKind::wind);
    EXPECT_EQ(clip->frame_count, 18u);  // 1.5 s × 12 fps
    EXPECT_DOUBLE_EQ(clip->fps, 12.0);
    EXPECT_DOUBLE_EQ(clip->start_time, 0.5);  // after the warm-up
    EXPECT_TRUE(clip->has_normals());

    // The same tree the generator makes, and it moves.
    GenerateOptions options;
    options.detail = 0.3f;
    options.leaves = false;
    const Result<TreeModel> model = generate_tree(*preset_parameters("apple"), options);
    ASSERT_TRUE(model.ok());
    ASSERT_EQ(clip->vertex_count, model->mesh.vertex_count());
    const auto first = clip->frame_positions(0);
    const auto last = clip->frame_positions(clip->frame_count - 1);
    float moved = 0.0f;
    for (std::size_t i = 0; i < first.size(); ++i)
        moved = std::max(moved, std::abs(last[i] - first[i]));
    EXPECT_GT(moved, 1e-5f);
    EXPECT_TRUE(std::filesystem::exists(picture));
    EXPECT_GT(std::filesystem::file_size(picture), 1000u);
}

TEST(ClipCommands, TheWindSeedChangesTheClipAndOnlyIt) {
    test::ScratchDir dir("cli-wind-seed");
    auto bake = [&](const std::string& name, const std::string& seed) {
        const std::string out = dir.file(name);
        const test::CommandResult r =
            treecage("wind " + small_tree + " --seconds 0.5 --fps 10 --no-normals --seed " + seed +
                     " --out " + out);
        EXPECT_EQ(r.exit_code, 0) << r.output;
        return read_baked_clip(out);
    };
    const Result<BakedClip> a = bake("a.tcclip", "3"), b = bake("b.tcclip", "3"),
                            c = bake("c.tcclip", "4");
    ASSERT_TRUE(a.ok() && b.ok() && c.ok());
    EXPECT_EQ(a->positions, b->positions);        // deterministic
    EXPECT_NE(a->positions, c->positions);        // the seed is the wind's
    EXPECT_EQ(a->vertex_count, c->vertex_count);  // not the tree's
}

TEST(ClipCommands, GrowBakesFromSeedlingToTree) {
    test::ScratchDir dir("cli-grow");
    const std::string out = dir.file("grow.tcclip");
    const test::CommandResult baked =
        treecage("grow " + small_tree + " --seconds 2 --settle 0.5 --fps 10 --out " + out);
    ASSERT_EQ(baked.exit_code, 0) << baked.output;
    EXPECT_TRUE(contains(baked.output, "growth:")) << baked.output;
    const Result<BakedClip> clip = read_baked_clip(out);
    ASSERT_TRUE(clip.ok()) << clip.error().message;
    EXPECT_EQ(clip->kind, ClipKind::growth);
    EXPECT_EQ(clip->frame_count, 26u);  // frames at 0, 0.1, …, 2.5 s
    // Frame 0 is a stub; the last frame is the full tree.
    auto height = [&](std::size_t frame) {
        float top = -1e30f;
        const auto p = clip->frame_positions(frame);
        for (std::size_t v = 0; v < clip->vertex_count; ++v)
            top = std::max(top, p[3 * v + 1]);
        return top;
    };
    EXPECT_LT(height(0), 0.2f * height(clip->frame_count - 1));
}

TEST(ClipCommands, WindWritesAnimatedGltfAndACollisionReport) {
    test::ScratchDir dir("cli-wind-gltf");
    for (const char* encoding : {"keyframes", "cage"}) {
        const std::string out = dir.file(std::string("wind-") + encoding + ".glb");
        const std::string report = dir.file(std::string("collisions-") + encoding + ".json");
        const test::CommandResult baked =
            treecage("wind " + small_tree + " --seconds 1 --fps 10 --encoding " + encoding +
                     " --out " + out + " --collisions " + report);
        ASSERT_EQ(baked.exit_code, 0) << baked.output;
        EXPECT_TRUE(contains(baked.output, std::string(encoding) + " encoding")) << baked.output;
        EXPECT_TRUE(contains(baked.output, "collisions:")) << baked.output;
        // Our importer reads the animated file back as the rest tree.
        const Result<ImportedTree> tree = load_tree(out);
        ASSERT_TRUE(tree.ok()) << tree.error().message;
        EXPECT_EQ(tree->model.branches.size(), 557u);
        ASSERT_TRUE(std::filesystem::exists(report));
        EXPECT_GT(std::filesystem::file_size(report), 10u);
    }
    // An encoding that does not exist is a usage error, and nothing is written.
    const test::CommandResult bad =
        treecage("wind " + small_tree + " --encoding mpeg --out " + dir.file("bad.glb"));
    EXPECT_EQ(bad.exit_code, 2) << bad.output;
    EXPECT_TRUE(contains(bad.output, "--encoding")) << bad.output;
    EXPECT_FALSE(std::filesystem::exists(dir.file("bad.glb")));
}

TEST(ClipCommands, BadParametersAreNamedAndWriteNothing) {
    test::ScratchDir dir("cli-clip-bad");
    const std::string out = dir.file("x.tcclip");
    struct Case {
        std::string arguments;
        std::string names;  // what the message must name
    };
    const std::vector<Case> cases = {
        {"wind --fps 0", "--fps"},
        {"wind --fps -30", "--fps"},
        {"wind --fps nan", "--fps"},
        {"wind --seconds 0", "--seconds"},
        {"wind --seconds -2", "--seconds"},
        {"wind --seconds inf", "--seconds"},
        {"wind --seconds 1e9", "--seconds"},
        {"wind --wind-speed 0", "--wind-speed"},
        {"wind --wind-speed nan", "--wind-speed"},
        {"wind --gusts -1", "--gusts"},
        {"wind --stiffness 0", "--stiffness"},
        {"wind --warmup -1", "--warmup"},
        {"wind --w 1.5", "--w"},
        {"wind --wind hurricane", "--wind"},
        {"grow --fps 0", "--fps"},
        {"grow --seconds 0", "--seconds"},
        {"grow --seconds nan", "--seconds"},
        {"grow --settle -1", "--settle"},
        {"grow --steepness 0", "--steepness"},
    };
    for (const Case& c : cases) {
        const test::CommandResult r = treecage(c.arguments + " --out " + out);
        EXPECT_EQ(r.exit_code, 2) << c.arguments << "\n" << r.output;
        EXPECT_TRUE(contains(r.output, c.names)) << c.arguments << "\n" << r.output;
        EXPECT_FALSE(std::filesystem::exists(out)) << c.arguments;
    }
}

TEST(ClipCommands, BadOutputsFailBeforeTheBakeAndWriteNothing) {
    test::ScratchDir dir("cli-clip-out");
    // An extension that names no clip form: said before any work, exit 1.
    const test::CommandResult txt = treecage("wind " + small_tree + " --out " + dir.file("x.txt"));
    EXPECT_EQ(txt.exit_code, 1) << txt.output;
    EXPECT_TRUE(contains(txt.output, ".tcclip")) << txt.output;
    EXPECT_FALSE(std::filesystem::exists(dir.file("x.txt")));
    // A folder that does not exist: the error names the path, nothing is left behind.
    const std::string missing = dir.file("no/such/folder/x.tcclip");
    const test::CommandResult r =
        treecage("wind " + small_tree + " --seconds 0.2 --fps 10 --out " + missing);
    EXPECT_EQ(r.exit_code, 1) << r.output;
    EXPECT_TRUE(contains(r.output, "no/such/folder")) << r.output;
    EXPECT_TRUE(std::filesystem::is_empty(dir.path())) << "left a file behind";
    // A tree that is neither a preset nor a file.
    const test::CommandResult tree = treecage("grow oak-of-dreams --out " + dir.file("g.tcclip"));
    EXPECT_EQ(tree.exit_code, 1) << tree.output;
    EXPECT_TRUE(contains(tree.output, "oak-of-dreams")) << tree.output;
}

}  // namespace
}  // namespace treecage
