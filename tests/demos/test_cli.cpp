// The treecage program as a user meets it when things go right: help on every
// subcommand, a tree written and read back. Every bad input (exit codes,
// messages, no partial output) is a row of docs/error-paths.md, run by
// test_error_paths.cpp.

#include <filesystem>

#include <gtest/gtest.h>

#include "cli_test.hpp"

namespace treecage {
namespace {

using test::contains;
using test::treecage;

TEST(Cli, HelpOnEverySubcommand) {
    for (const char* command : {"", "generate", "info", "deform"}) {
        const test::CommandResult result = treecage(std::string(command) + " --help");
        EXPECT_EQ(result.exit_code, 0) << command << "\n" << result.output;
        EXPECT_TRUE(contains(result.output, "Usage")) << result.output;
    }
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

}  // namespace
}  // namespace treecage
