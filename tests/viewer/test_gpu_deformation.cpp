// The vertex shader's cage deformation against the CPU deformer (DeformJob), read back through
// transform feedback: the same positions within 1e-5 × tree height, for a simulated wind frame
// and for large random controls, on the nested rig the timeline uses.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "gl_test_context.hpp"
#include "test_support.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/viewer/animated_tree.hpp"
#include "treecage/viewer/tree_renderer.hpp"

namespace treecage {
namespace {

TreeModel low_detail_apple() {
    Result<TreeParameters> parameters = preset_parameters("apple");
    EXPECT_TRUE(parameters.ok());
    GenerateOptions options;
    options.detail = 0.4f;
    Result<TreeModel> model = generate_tree(*parameters, options);
    EXPECT_TRUE(model.ok()) << (model ? "" : model.error().message);
    return std::move(model).value();
}

// Largest |GPU − CPU| over all coordinates, and the largest displacement from rest.
struct Comparison {
    double max_difference = 0.0;
    double max_displacement = 0.0;
};

Comparison compare(TreeRenderer& renderer, const Binding& binding,
                   std::span<const float> controls) {
    std::vector<float> cpu(3 * binding.vertex_count());
    DeformJob job;
    job.binding = &binding;
    job.controls = controls;
    job.positions = cpu;
    EXPECT_TRUE(job.Run().ok());
    EXPECT_TRUE(renderer.set_controls(controls).ok());
    std::vector<float> gpu;
    EXPECT_TRUE(renderer.read_back_positions(gpu).ok());
    EXPECT_EQ(gpu.size(), cpu.size());
    Comparison result;
    std::array<float, 3> rest{};
    for (std::uint32_t v = 0; v < binding.vertex_count(); ++v) {
        binding.rest_position(v, rest);
        for (std::size_t c = 0; c < 3; ++c) {
            const std::size_t i = 3 * std::size_t{v} + c;
            result.max_difference =
                std::max(result.max_difference, static_cast<double>(std::abs(gpu[i] - cpu[i])));
            result.max_displacement =
                std::max(result.max_displacement, static_cast<double>(std::abs(cpu[i] - rest[c])));
        }
    }
    return result;
}

TEST(GpuDeformation, MatchesCpuDeformerForAWindFrame) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    TimelineSettings settings;
    settings.wind = WindSettings::strong();
    Result<AnimatedTree> tree = AnimatedTree::create(low_detail_apple(), settings);
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    ASSERT_TRUE(tree->advance_to(2.0).ok());
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    const Binding& binding = tree->timeline().binding();
    ASSERT_TRUE(renderer->set_tree(tree->model().mesh, &binding).ok());
    ASSERT_GT(binding.max_weights_per_vertex(), 16u);  // more than GL 3.3's attribute slots

    const Comparison wind = compare(*renderer, binding, tree->controls());
    const double height = tree->height();
    // The frame really moves the tree (a shader that ignored the controls would fail) ...
    EXPECT_GT(wind.max_displacement, 1e-3 * height);
    // ... and the GPU puts every vertex where the CPU does.
    EXPECT_LE(wind.max_difference, 1e-5 * height);
    std::printf(
        "wind frame: max |GPU - CPU| = %.3g m = %.3g x tree height (%.3g m), largest "
        "displacement %.3g m, %zu weights per vertex at most\n",
        wind.max_difference, wind.max_difference / height, height, wind.max_displacement,
        binding.max_weights_per_vertex());
    // The same agreement against the positions the engine's timeline machinery reports.
    const std::span<const float> cpu = tree->cpu_positions();
    std::vector<float> gpu;
    ASSERT_TRUE(renderer->read_back_positions(gpu).ok());
    double worst = 0.0;
    for (std::size_t i = 0; i < cpu.size(); ++i)
        worst = std::max(worst, static_cast<double>(std::abs(gpu[i] - cpu[i])));
    EXPECT_LE(worst, 1e-5 * height);
}

TEST(GpuDeformation, MatchesCpuDeformerForLargeRandomControls) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    Result<AnimatedTree> tree = AnimatedTree::create(low_detail_apple(), TimelineSettings{});
    ASSERT_TRUE(tree.ok()) << tree.error().message;
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    const Binding& binding = tree->timeline().binding();
    ASSERT_TRUE(renderer->set_tree(tree->model().mesh, &binding).ok());
    const double height = tree->height();
    std::mt19937 random(7);
    std::uniform_real_distribution<float> offset(-0.1f, 0.1f);
    std::vector<float> controls(3 * binding.control_count());
    for (int trial = 0; trial < 3; ++trial) {
        for (float& c : controls)
            c = offset(random) * static_cast<float>(height);
        const Comparison random_frame = compare(*renderer, binding, controls);
        EXPECT_GT(random_frame.max_displacement, 0.05 * height);
        EXPECT_LE(random_frame.max_difference, 1e-5 * height) << "trial " << trial;
        std::printf("random controls %d: max |GPU - CPU| = %.3g x tree height\n", trial,
                    random_frame.max_difference / height);
    }
    // Zero controls give the rest pose exactly as the binding stores it.
    std::fill(controls.begin(), controls.end(), 0.0f);
    EXPECT_EQ(compare(*renderer, binding, controls).max_difference, 0.0);
}

TEST(GpuDeformation, CpuPositionsPassThroughUnchanged) {
    TREECAGE_OPEN_GL_OR_SKIP(context, 64, 64);
    const TreeModel model = test::small_tree();
    Result<TreeRenderer> renderer = TreeRenderer::create();
    ASSERT_TRUE(renderer.ok()) << renderer.error().message;
    ASSERT_TRUE(renderer->set_tree(model.mesh, nullptr).ok());
    EXPECT_FALSE(renderer->set_controls(std::vector<float>(3, 0.0f)).ok());  // no binding
    std::vector<float> moved(3 * model.mesh.vertex_count());
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        for (int c = 0; c < 3; ++c)
            moved[3 * v + static_cast<std::size_t>(c)] =
                model.mesh.positions[v][c] + 0.25f * static_cast<float>(c + 1);
    ASSERT_TRUE(renderer->set_positions(moved).ok());
    EXPECT_FALSE(renderer->set_positions(std::vector<float>(5, 0.0f)).ok());
    std::vector<float> back;
    ASSERT_TRUE(renderer->read_back_positions(back).ok());
    EXPECT_EQ(back, moved);
}

}  // namespace
}  // namespace treecage
