// `treecage render` and `treecage view` from the outside: a picture that is a real PNG of the
// requested size with a tree in it, a video through ffmpeg, and clear failures — no display,
// nothing to write, a bad file — that exit non-zero and leave no output behind.

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "gl_test_context.hpp"
#include "test_support.hpp"
#include "treecage/viewer/video_writer.hpp"

#include <stb/stb_image.h>

namespace treecage {
namespace {

const std::string cli = TREECAGE_CLI;

std::string read_text(const std::string& path) {
    std::ifstream in(path);
    std::stringstream text;
    text << in.rdbuf();
    return text.str();
}

TEST(ViewCommand, WithoutADisplayPointsToTheHeadlessCommand) {
    const test::CommandResult result =
        test::run_command("env -u DISPLAY -u WAYLAND_DISPLAY " + cli + " view apple 2>&1");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_NE(result.output.find("needs a display"), std::string::npos) << result.output;
    EXPECT_NE(result.output.find("treecage render"), std::string::npos) << result.output;
}

TEST(RenderCommand, WithoutADisplaySaysToUseXvfb) {
    test::ScratchDir dir("render_no_display");
    const std::string out = dir.file("tree.png");
    const test::CommandResult result = test::run_command(
        "env -u DISPLAY -u WAYLAND_DISPLAY " + cli + " render apple --out " + out + " 2>&1");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_NE(result.output.find("xvfb-run"), std::string::npos) << result.output;
    EXPECT_FALSE(std::filesystem::exists(out));
}

TEST(RenderCommand, NothingToWriteIsAnError) {
    const test::CommandResult result = test::run_command(cli + " render apple 2>&1");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_NE(result.output.find("--out"), std::string::npos) << result.output;
}

TEST(RenderCommand, WritesAPictureOfTheRequestedSize) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    test::ScratchDir dir("render_picture");
    const std::string out = dir.file("tree.png");
    const test::CommandResult result =
        test::run_command(cli + " render apple --detail 0.4 --clip wind --time 1.5 --width 200 " +
                          "--height 150 --cages --out " + out + " 2>&1");
    ASSERT_EQ(result.exit_code, 0) << result.output;
    int width = 0, height = 0, channels = 0;
    unsigned char* pixels = stbi_load(out.c_str(), &width, &height, &channels, 3);
    ASSERT_NE(pixels, nullptr);
    EXPECT_EQ(width, 200);
    EXPECT_EQ(height, 150);
    // Not one colour: sky, ground, bark, leaves and cage lines.
    int distinct_rows = 0;
    for (int y = 1; y < height; ++y)
        if (std::memcmp(pixels + 3 * width * y, pixels + 3 * width * (y - 1), 3u * width) != 0)
            ++distinct_rows;
    stbi_image_free(pixels);
    EXPECT_GT(distinct_rows, height / 2);
}

TEST(RenderCommand, WritesAVideoThroughFfmpeg) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    if (!ffmpeg_available()) GTEST_SKIP() << "no ffmpeg on the PATH";
    test::ScratchDir dir("render_video");
    const std::string out = dir.file("wind.mp4");
    const test::CommandResult result =
        test::run_command(cli + " render birch --detail 0.3 --clip wind --frames 6 --width 160 " +
                          "--height 120 --quiet --video " + out + " 2>&1");
    ASSERT_EQ(result.exit_code, 0) << result.output;
    EXPECT_NE(result.output.find("6 frames"), std::string::npos) << result.output;
    ASSERT_TRUE(std::filesystem::exists(out));
    EXPECT_GT(std::filesystem::file_size(out), 1000u);
    // Nothing else is left in the folder (no temporary video, no ffmpeg log).
    int files = 0;
    for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(dir.path()))
        ++files;
    EXPECT_EQ(files, 1);
}

TEST(RenderCommand, OddSizeForMp4IsAnErrorAndLeavesNothing) {
    test::ScratchDir dir("render_odd");
    const std::string out = dir.file("wind.mp4");
    const test::CommandResult result =
        test::run_command(cli + " render apple --width 201 --height 150 --video " + out + " 2>&1");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_NE(result.output.find("even"), std::string::npos) << result.output;
    EXPECT_FALSE(std::filesystem::exists(out));
}

TEST(ViewCommand, HeadlessRunLoadsEditsAndChecksContacts) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    const std::string edits = std::string(TREECAGE_TEST_DATA) + "/../../docs/edits/apple-fig4.json";
    const test::CommandResult result = test::run_command(
        cli + " view apple --detail 0.4 --depth 2 --edit " + edits +
        " --headless --frames 4 --cages --contacts --width 320 --height 240 2>&1");
    ASSERT_EQ(result.exit_code, 0) << result.output;
    EXPECT_NE(result.output.find("4 frames"), std::string::npos) << result.output;
    EXPECT_EQ(result.output.find("edits:     0"), std::string::npos) << result.output;
    EXPECT_NE(result.output.find("contacts:"), std::string::npos) << result.output;
}

TEST(ViewCommand, GrowthClipTakesEditsAndTheStateIsWrittenAtExit) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    test::ScratchDir dir("view_state");
    const std::string edits = std::string(TREECAGE_TEST_DATA) + "/../../docs/edits/apple-fig4.json";
    const std::string state = dir.file("state.json"), saved = dir.file("saved.json");
    const test::CommandResult result =
        test::run_command(cli + " view apple --detail 0.4 --clip grow --edit " + edits +
                          " --headless --frames 3 --width 320 --height 240 --state-out " + state +
                          " --save-edits-on-exit " + saved + " 2>&1");
    ASSERT_EQ(result.exit_code, 0) << result.output;
    EXPECT_NE(result.output.find("edits:     4"), std::string::npos) << result.output;
    EXPECT_NE(result.output.find("normals:"), std::string::npos) << result.output;
    const std::string text = read_text(state);
    EXPECT_NE(text.find("\"clip\": \"grow\""), std::string::npos) << text;
    EXPECT_NE(text.find("\"frames\": 3"), std::string::npos) << text;
    EXPECT_NE(text.find("\"drag cage vertices\": ["), std::string::npos) << text;
    // The saved edits are the loaded ones: four, on the trunk's cage (index 0).
    const std::string edits_text = read_text(saved);
    std::size_t count = 0;
    for (std::size_t at = edits_text.find("\"cage\""); at != std::string::npos;
         at = edits_text.find("\"cage\"", at + 1))
        ++count;
    EXPECT_EQ(count, 4u) << edits_text;
}

TEST(ViewCommand, UnwritableStateFileIsAnErrorNamingIt) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    const test::CommandResult result =
        test::run_command(cli + " view apple --detail 0.4 --headless --frames 2 --width 320 " +
                          "--height 240 --state-out /nonexistent/folder/state.json 2>&1");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_NE(result.output.find("/nonexistent/folder/state.json"), std::string::npos)
        << result.output;
}

TEST(ViewCommand, BadEditsFileIsAnError) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    const test::CommandResult result = test::run_command(
        cli + " view apple --detail 0.4 --edit /nonexistent/edits.json --headless --frames 2 2>&1");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_NE(result.output.find("/nonexistent/edits.json"), std::string::npos) << result.output;
}

}  // namespace
}  // namespace treecage
