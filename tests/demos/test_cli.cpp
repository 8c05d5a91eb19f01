// The treecage program as a user meets it: exit codes, messages, and no partial
// output files.

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace treecage {
namespace {

const std::string cli = TREECAGE_CLI;

test::CommandResult treecage(const std::string& arguments) {
    return test::run_command(cli + " " + arguments);
}

bool contains(const std::string& text, const std::string& fragment) {
    return text.find(fragment) != std::string::npos;
}

TEST(Cli, HelpOnEverySubcommand) {
    for (const char* command : {"", "generate", "info"}) {
        const test::CommandResult result = treecage(std::string(command) + " --help");
        EXPECT_EQ(result.exit_code, 0) << command << "\n" << result.output;
        EXPECT_TRUE(contains(result.output, "Usage")) << result.output;
    }
}

TEST(Cli, UnknownOptionNamesItAndExitsWith2) {
    const test::CommandResult result = treecage("generate --out x.glb --frobnicate 3");
    EXPECT_EQ(result.exit_code, 2) << result.output;
    EXPECT_TRUE(contains(result.output, "--frobnicate")) << result.output;
}

TEST(Cli, BadValuesNameTheOptionAndExitWith2) {
    test::ScratchDir dir("cli-bad-values");
    const std::string out = dir.file("tree.glb");
    for (const char* bad :
         {"--detail nan", "--detail -1", "--detail inf", "--seed banana", "--preset oak"}) {
        const test::CommandResult result =
            treecage("generate " + std::string(bad) + " --out " + out);
        EXPECT_EQ(result.exit_code, 2) << bad << "\n" << result.output;
        const std::string option = std::string(bad).substr(0, std::string(bad).find(' '));
        EXPECT_TRUE(contains(result.output, option)) << bad << "\n" << result.output;
        EXPECT_FALSE(std::filesystem::exists(out)) << bad;
    }
}

TEST(Cli, MissingSubcommandIsAUsageError) {
    EXPECT_EQ(treecage("").exit_code, 2);
}

TEST(Cli, GenerateWritesATreeThatInfoReadsBack) {
    test::ScratchDir dir("cli-generate");
    const std::string out = dir.file("birch.glb");
    const test::CommandResult generated = treecage("generate --preset birch --seed 7 --out " + out);
    ASSERT_EQ(generated.exit_code, 0) << generated.output;
    ASSERT_TRUE(std::filesystem::exists(out));
    EXPECT_TRUE(contains(generated.output, "vertices:")) << generated.output;
    const test::CommandResult info = treecage("info " + out);
    ASSERT_EQ(info.exit_code, 0) << info.output;
    EXPECT_TRUE(contains(info.output, "order 1: 1")) << info.output;
    EXPECT_TRUE(contains(info.output, "hierarchy:")) << info.output;
    // The preset named directly gives the same counts as its export read back.
    const test::CommandResult preset = treecage("info birch --seed 7");
    ASSERT_EQ(preset.exit_code, 0) << preset.output;
    auto line = [](const std::string& text, const std::string& key) {
        const auto at = text.find(key);
        return text.substr(at, text.find('\n', at) - at);
    };
    EXPECT_EQ(line(info.output, "branches:"), line(preset.output, "branches:"));
    EXPECT_EQ(line(info.output, "triangles:"), line(preset.output, "triangles:"));
}

TEST(Cli, UnwritableOutputIsAnErrorNamingThePath) {
    const test::CommandResult result = treecage("generate --out /nonexistent-dir/tree.glb");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_TRUE(contains(result.output, "/nonexistent-dir/tree.glb")) << result.output;
}

TEST(Cli, UnknownOutputFormat) {
    test::ScratchDir dir("cli-format");
    const test::CommandResult result = treecage("generate --out " + dir.file("tree.stl"));
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_TRUE(contains(result.output, ".stl")) << result.output;
    EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

TEST(Cli, InfoOnAMissingFileNamesIt) {
    const test::CommandResult result = treecage("info /no/such/tree.glb");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_TRUE(contains(result.output, "/no/such/tree.glb")) << result.output;
}

TEST(Cli, InfoOnGarbageSaysWhatIsWrong) {
    test::ScratchDir dir("cli-garbage");
    const std::string path = dir.file("garbage.glb");
    std::ofstream(path) << "this is not a glb file at all";
    const test::CommandResult result = treecage("info " + path);
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_TRUE(contains(result.output, path)) << result.output;
}

TEST(Cli, NeitherFileNorPreset) {
    const test::CommandResult result = treecage("info oak");
    EXPECT_EQ(result.exit_code, 1) << result.output;
    EXPECT_TRUE(contains(result.output, "apple")) << result.output;
}

}  // namespace
}  // namespace treecage
