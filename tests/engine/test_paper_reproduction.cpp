// The paper's claim, measured: a trunk edit reaches the whole crown, and the local cages keep
// the limbs' shape — the more, the smaller w (Figs. 4 and 5: apple at w = 0.2, birch at 0.3).

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_carrier.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/shape_metrics.hpp"

namespace treecage {
namespace {

double median_limb_error(const TreeModel& model, const CageRig& rig, float w, CarryMode mode) {
    BindOptions options;
    options.global_weight = w;
    const Binding binding = build_binding(model.mesh, rig, options).value();
    // The paper's edit: the trunk cage's upper vertices moved almost horizontally — shifted
    // sideways and turned about the trunk. (A plain shift of the whole top ring is an exact
    // affine map, a shear, which global and local cages reproduce alike whatever w is.)
    const float height = tree_height(model);
    const CageCarrier carrier = CageCarrier::build(rig, binding, mode).value();
    std::vector<float> offsets(3 * binding.control_count(), 0.0f);
    std::vector<CageEdit> edits;
    const std::span<const float> trunk = rig.cage_vertices(0);
    const std::vector<std::uint32_t> top = cage_ring_vertices(rig, 0, rig.cages[0].segments);
    glm::vec3 centre(0.0f);
    for (std::uint32_t k : top)
        centre += glm::vec3(trunk[3 * k], trunk[3 * k + 1], trunk[3 * k + 2]);
    centre /= static_cast<float>(top.size());
    const float c = std::cos(0.5f), s = std::sin(0.5f);
    for (std::uint32_t k : top) {
        const glm::vec3 p = glm::vec3(trunk[3 * k], trunk[3 * k + 1], trunk[3 * k + 2]) - centre;
        const glm::vec3 turned(c * p.x - s * p.z, p.y, s * p.x + c * p.z);
        edits.push_back({0,
                         {k},
                         CageEdit::Kind::position,
                         centre + turned + glm::vec3(0.3f * height, -0.02f * height, 0.0f)});
    }
    apply_cage_edits(edits, carrier, offsets);
    std::vector<float> scratch(offsets.size()), controls(offsets.size());
    carrier.controls(offsets, scratch, controls);
    std::vector<glm::vec3> positions(model.mesh.vertex_count());
    DeformJob job;
    job.binding = &binding;
    job.controls = controls;
    job.positions = {&positions[0].x, 3 * positions.size()};
    EXPECT_TRUE(job.Run().ok());
    std::vector<double> errors;
    for (const BranchShapeError& e : limb_shape_errors(model, positions))
        errors.push_back(e.relative_rms);
    std::sort(errors.begin(), errors.end());
    return errors[errors.size() / 2];
}

class PaperReproduction : public ::testing::TestWithParam<const char*> {};

TEST_P(PaperReproduction, LocalCagesKeepLimbShapeMoreAsWFalls) {
    GenerateOptions generate;
    generate.detail = 0.3f;
    generate.leaves = false;
    const TreeModel model = generate_tree(preset_parameters(GetParam()).value(), generate).value();
    const CageRig rig = build_cage_rig(model, CageRigOptions{}).value();
    const double at_1 = median_limb_error(model, rig, 1.0f, CarryMode::similarity);
    const double at_03 = median_limb_error(model, rig, 0.3f, CarryMode::similarity);
    const double at_02 = median_limb_error(model, rig, 0.2f, CarryMode::similarity);
    const double at_0 = median_limb_error(model, rig, 0.0f, CarryMode::similarity);
    std::printf("%s: median limb RMS / length at w = 1: %.5f, 0.3: %.5f, 0.2: %.5f, 0: %.5f\n",
                GetParam(), at_1, at_03, at_02, at_0);
    EXPECT_GT(at_1, at_03);
    EXPECT_GT(at_03, at_02);
    EXPECT_GT(at_02, at_0);
    // With the global cage alone the limbs bend and shear; carried as shapes, the local cages
    // move them almost rigidly.
    EXPECT_LT(at_0, 0.1 * at_1);
    // Carried linearly by the trunk's MVC field, the local cages deform their limbs much as the
    // global cage does: w hardly matters. That is why children are carried as shapes.
    const double linear_at_02 = median_limb_error(model, rig, 0.2f, CarryMode::linear);
    std::printf("%s: linear carrying at w = 0.2: %.5f\n", GetParam(), linear_at_02);
    EXPECT_GT(linear_at_02, 0.5 * at_1);
}

INSTANTIATE_TEST_SUITE_P(Presets, PaperReproduction, ::testing::Values("apple", "birch"));

TEST(ShapeMetrics, SimilarityFitIgnoresRigidMotionAndUniformScale) {
    const TreeModel model = test::small_tree();
    const std::vector<glm::vec3>& rest = model.mesh.positions;
    std::vector<glm::vec3> moved;
    const float c = std::cos(0.7f), s = std::sin(0.7f);
    for (const glm::vec3& p : rest)
        moved.push_back(1.7f * glm::vec3(c * p.x - s * p.z, p.y, s * p.x + c * p.z) +
                        glm::vec3(3, -1, 2));
    EXPECT_LT(similarity_fit_rms(rest, moved), 1e-5);
    // A shear is not a similarity: the fit leaves a residual.
    std::vector<glm::vec3> sheared;
    for (const glm::vec3& p : rest)
        sheared.push_back(p + glm::vec3(0.3f * p.y, 0, 0));
    EXPECT_GT(similarity_fit_rms(rest, sheared), 0.05);
}

}  // namespace
}  // namespace treecage
