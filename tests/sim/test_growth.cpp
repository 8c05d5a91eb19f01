// Growth: a trunk stub at t = 0, the rest tree at the end, monotone lengths, no child before its
// bud on the parent exists, the pipe model at every time, and growth maps that are exact for
// every blend weight w because mean value coordinates reproduce affine maps.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "sim_fixtures.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/sim/growth.hpp"

namespace treecage {
namespace {

struct Grown {
    std::vector<float> positions, normals;
};

CageRig full_rig(const TreeModel& model) {
    int order = 1;
    for (const Branch& b : model.branches)
        order = std::max(order, b.order);
    CageRigOptions options;
    options.depth = order;
    Result<CageRig> rig = build_cage_rig(model, options);
    EXPECT_TRUE(rig.ok()) << (rig ? "" : rig.error().message);
    return std::move(*rig);
}

GrowthSchedule schedule_for(const TreeModel& model, const CageRig& rig,
                            const GrowthSettings& settings = {}) {
    Result<GrowthSchedule> schedule = GrowthSchedule::build(model, rig, settings);
    EXPECT_TRUE(schedule.ok()) << (schedule ? "" : schedule.error().message);
    return std::move(*schedule);
}

std::vector<float> flat(const std::vector<glm::vec3>& v) {
    std::vector<float> out;
    for (const glm::vec3& p : v)
        out.insert(out.end(), {p.x, p.y, p.z});
    return out;
}

// The grown rest tree at time t: growth maps from the rest cages applied to the rest mesh.
Grown grow_rest(const TreeModel& model, const CageRig& rig, const GrowthSchedule& schedule,
                double t) {
    std::vector<float> lengths(model.branches.size()), radii(model.branches.size());
    schedule.evaluate(t, lengths, radii, {});
    std::vector<float> transforms(rig.cages.size() * growth_transform_floats);
    std::vector<float> normal_transforms(rig.cages.size() * growth_normal_floats);
    schedule.cage_transforms(lengths, radii, rig.rest_vertices, transforms, normal_transforms);
    Grown out;
    const std::vector<float> positions = flat(model.mesh.positions);
    const std::vector<float> normals = flat(model.mesh.normals);
    out.positions.resize(positions.size());
    out.normals.resize(normals.size());
    GrowthJob job;
    job.positions_in = positions;
    job.normals_in = normals;
    job.vertex_cages = schedule.vertex_cages();
    job.cage_transforms = transforms;
    job.cage_normal_transforms = normal_transforms;
    job.positions_out = out.positions;
    job.normals_out = out.normals;
    EXPECT_TRUE(job.Run().ok());
    return out;
}

glm::vec3 at(const std::vector<float>& v, std::size_t i) {
    return {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
}

TEST(Growth, OnlyATrunkStubAtTheStart) {
    for (const TreeModel& model : {test::small_tree(), test::preset_tree("apple", 0.2f)}) {
        const CageRig rig = full_rig(model);
        const GrowthSchedule schedule = schedule_for(model, rig);
        const Grown g = grow_rest(model, rig, schedule, 0.0);
        const float height = tree_height(model);
        const float stub =
            schedule.settings().seedling_fraction * skeleton_length(model.branches[0].skeleton);
        const BranchVertices groups = branch_vertices(model);
        for (std::size_t b = 0; b < model.branches.size(); ++b) {
            const std::span<const std::uint32_t> vertices = groups.of(b);
            if (vertices.empty()) continue;
            if (b > 0) {
                EXPECT_EQ(schedule.length_fraction(b, 0.0), 0.0f);
                // Collapsed: every vertex of an unborn branch at one point.
                const glm::vec3 first = at(g.positions, vertices[0]);
                for (std::uint32_t v : vertices)
                    ASSERT_LT(glm::length(at(g.positions, v) - first), 1e-6f * height)
                        << "branch " << b;
            }
            // Everything lies within the stub's height (plus its thin radius).
            for (std::uint32_t v : vertices)
                ASSERT_LT(at(g.positions, v).y, stub * 1.2f + 0.01f) << "branch " << b;
        }
        EXPECT_FLOAT_EQ(schedule.length_fraction(0, 0.0), schedule.settings().seedling_fraction);
    }
}

TEST(Growth, TheRestTreeAtTheEnd) {
    for (const TreeModel& model : {test::small_tree(), test::preset_tree("apple", 0.2f)}) {
        const CageRig rig = full_rig(model);
        const GrowthSchedule schedule = schedule_for(model, rig);
        const float height = tree_height(model);
        for (double t : {schedule.end_time(), schedule.end_time() + 5.0}) {
            const Grown g = grow_rest(model, rig, schedule, t);
            for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
                ASSERT_LT(glm::length(at(g.positions, v) - model.mesh.positions[v]),
                          1e-5f * height);
                ASSERT_LT(glm::length(at(g.normals, v) - model.mesh.normals[v]), 1e-5f);
            }
        }
    }
}

TEST(Growth, LengthsAndRadiiGrowMonotonically) {
    const TreeModel model = test::preset_tree("apple", 0.2f);
    const CageRig rig = full_rig(model);
    const GrowthSchedule schedule = schedule_for(model, rig);
    const BranchVertices groups = branch_vertices(model);
    const std::size_t branches = model.branches.size();
    std::vector<float> lengths(branches), radii(branches), previous_lengths(branches, -1.0f),
        previous_radii(branches, -1.0f), previous_extent(branches, -1.0f);
    const float tolerance = 1e-6f * tree_height(model);
    for (int i = 0; i <= 100; ++i) {
        const double t = schedule.end_time() * i / 100.0;
        schedule.evaluate(t, lengths, radii, {});
        const Grown g = grow_rest(model, rig, schedule, t);
        for (std::size_t b = 0; b < branches; ++b) {
            ASSERT_GE(lengths[b], previous_lengths[b]) << "branch " << b << " at " << t;
            ASSERT_GE(radii[b], previous_radii[b]) << "branch " << b << " at " << t;
            // And in the geometry: the branch's extent along its rest axis.
            const std::vector<SkeletonPoint>& sk = model.branches[b].skeleton;
            const glm::vec3 axis = glm::normalize(sk.back().position - sk.front().position);
            float lo = 1e30f, hi = -1e30f;
            for (std::uint32_t v : groups.of(b)) {
                const float s = glm::dot(at(g.positions, v), axis);
                lo = std::min(lo, s);
                hi = std::max(hi, s);
            }
            if (groups.of(b).empty()) continue;
            ASSERT_GE(hi - lo, previous_extent[b] - tolerance) << "branch " << b << " at " << t;
            previous_extent[b] = hi - lo;
        }
        previous_lengths = lengths;
        previous_radii = radii;
    }
}

TEST(Growth, NoChildAppearsBeforeItsBudOnTheParentHasGrown) {
    const TreeModel model = test::preset_tree("apple", 0.2f);
    const CageRig rig = full_rig(model);
    const GrowthSchedule schedule = schedule_for(model, rig);
    for (int i = 0; i <= 400; ++i) {
        const double t = schedule.end_time() * i / 400.0;
        for (std::size_t b = 1; b < model.branches.size(); ++b) {
            if (schedule.length_fraction(b, t) <= 0.0f) continue;
            const auto parent = static_cast<std::size_t>(model.branches[b].parent);
            ASSERT_GE(schedule.length_fraction(parent, t), model.branches[b].attach_parameter)
                << "branch " << b << " at t = " << t;
        }
    }
    // And every branch is born at some point before the end.
    for (std::size_t b = 0; b < model.branches.size(); ++b)
        EXPECT_LT(schedule.birth_time(b), schedule.end_time());
}

TEST(Growth, ThePipeModelHoldsAtEveryTime) {
    const TreeModel model = test::preset_tree("apple", 0.2f);
    const CageRig rig = full_rig(model);
    const GrowthSchedule schedule = schedule_for(model, rig);
    const double n = schedule.settings().pipe_exponent;
    const std::size_t branches = model.branches.size();
    std::vector<float> lengths(branches), fractions(branches), radii(branches);
    std::vector<double> own(branches, -1.0);
    for (int i = 1; i <= 50; ++i) {
        schedule.evaluate(schedule.end_time() * i / 50.0, lengths, fractions, radii);
        std::vector<double> children(branches, 0.0);
        for (std::size_t b = 1; b < branches; ++b)
            children[static_cast<std::size_t>(model.branches[b].parent)] +=
                std::pow(double(radii[b]), n);
        for (std::size_t b = 0; b < branches; ++b) {
            const double total = std::pow(double(radii[b]), n);
            ASSERT_GE(total, children[b] * (1.0 - 1e-5)) << "branch " << b;
            if (lengths[b] <= 0.0f) continue;
            // r_b^n − Σ r_c^n = (r_own·λ)^n with r_own the same at every time.
            const double implied =
                std::pow(std::max(total - children[b], 0.0), 1.0 / n) / lengths[b];
            if (own[b] < 0.0) own[b] = implied;
            ASSERT_NEAR(implied, own[b], 2e-3 * own[b]) << "branch " << b;
        }
    }
}

TEST(Growth, UnbornBranchesCollapseOntoTheirGrownAttachment) {
    const TreeModel model = test::small_tree();  // the twig (3) sits on the limb (1)
    const CageRig rig = full_rig(model);
    const GrowthSchedule schedule = schedule_for(model, rig);
    // A time when the limb grows but the twig is not born yet.
    const double t = 0.5 * (schedule.birth_time(1) + schedule.birth_time(3));
    ASSERT_GT(schedule.length_fraction(1, t), 0.0f);
    ASSERT_EQ(schedule.length_fraction(3, t), 0.0f);
    const Grown g = grow_rest(model, rig, schedule, t);
    std::vector<float> lengths(4), radii(4);
    schedule.evaluate(t, lengths, radii, {});
    std::vector<float> transforms(rig.cages.size() * growth_transform_floats);
    std::vector<float> normal_transforms(rig.cages.size() * growth_normal_floats);
    schedule.cage_transforms(lengths, radii, rig.rest_vertices, transforms, normal_transforms);
    // Where the limb's map puts the twig's base.
    const float* A = transforms.data() + growth_transform_floats * std::size_t(rig.branch_cage[1]);
    const glm::vec3 base = model.branches[3].skeleton.front().position;
    glm::vec3 expected;
    for (int i = 0; i < 3; ++i)
        expected[i] =
            A[4 * i] * base.x + A[4 * i + 1] * base.y + A[4 * i + 2] * base.z + A[4 * i + 3];
    const BranchVertices groups = branch_vertices(model);
    for (std::uint32_t v : groups.of(3))
        EXPECT_LT(glm::length(at(g.positions, v) - expected), 1e-6f);
}

// The growth job's x = A_c(deformed(v)) against the deformer run on cages that were all scaled
// by A_c: the same, for w = 0, 0.3 and 1, on a deformed (not resting) tree.
TEST(Growth, AffineGrowthIsExactForEveryBlendWeight) {
    const TreeModel model = test::small_tree();
    const CageRig rig = full_rig(model);
    const GrowthSchedule schedule = schedule_for(model, rig);
    const float height = tree_height(model);
    const std::size_t K = rig.vertex_count(), V = model.mesh.vertex_count();
    for (float w : {0.0f, 0.3f, 1.0f}) {
        BindOptions options;
        options.global_weight = w;
        Result<Binding> binding = build_binding(model.mesh, rig, options);
        ASSERT_TRUE(binding.ok());
        // Some deformation: every cage vertex moved smoothly by its position.
        std::vector<float> controls(3 * K);
        for (std::size_t k = 0; k < K; ++k)
            for (int i = 0; i < 3; ++i)
                controls[3 * k + i] =
                    0.03f * std::sin(1.7f * rig.rest_vertices[3 * k + (i + 1) % 3] + float(i));
        std::vector<float> cage_positions(3 * K);
        cage_positions_from_controls(*binding, controls, cage_positions);
        std::vector<float> deformed(3 * V), grown(3 * V);
        DeformJob deform{&*binding, controls, deformed, {}, 1};
        ASSERT_TRUE(deform.Run().ok());

        for (double fraction : {0.15, 0.45, 0.8}) {
            const double t = fraction * schedule.end_time();
            std::vector<float> lengths(model.branches.size()), radii(model.branches.size());
            schedule.evaluate(t, lengths, radii, {});
            std::vector<float> transforms(rig.cages.size() * growth_transform_floats);
            std::vector<float> normal_transforms(rig.cages.size() * growth_normal_floats);
            schedule.cage_transforms(lengths, radii, cage_positions, transforms, normal_transforms);
            GrowthJob job;
            job.positions_in = deformed;
            job.vertex_cages = schedule.vertex_cages();
            job.cage_transforms = transforms;
            job.positions_out = grown;
            ASSERT_TRUE(job.Run().ok());

            for (std::size_t c = 0; c < rig.cages.size(); ++c) {
                // Every cage of c's chain scaled by A_c.
                std::vector<float> scaled = cage_positions;
                const float* A = transforms.data() + growth_transform_floats * c;
                for (std::int32_t a = std::int32_t(c); a >= 0; a = rig.cages[a].parent)
                    for (std::uint32_t k = 0; k < rig.cages[a].vertex_count; ++k) {
                        const std::size_t i = 3 * std::size_t(rig.cages[a].first_vertex + k);
                        const glm::vec3 p = at(cage_positions, i / 3);
                        for (int r = 0; r < 3; ++r)
                            scaled[i + r] = A[4 * r] * p.x + A[4 * r + 1] * p.y +
                                            A[4 * r + 2] * p.z + A[4 * r + 3];
                    }
                std::vector<float> scaled_controls(3 * K), positions(3 * V);
                controls_from_cage_positions(*binding, scaled, scaled_controls);
                DeformJob scaled_deform{&*binding, scaled_controls, positions, {}, 1};
                ASSERT_TRUE(scaled_deform.Run().ok());
                for (std::size_t v = 0; v < V; ++v) {
                    if (schedule.vertex_cages()[v] != c) continue;
                    ASSERT_LT(glm::length(at(positions, v) - at(grown, v)), 1e-5f * height)
                        << "w = " << w << ", t = " << t << ", cage " << c << ", vertex " << v;
                }
            }
        }
    }
}

TEST(Growth, NormalsFollowTheInverseTranspose) {
    const TreeModel model = test::small_tree();
    const CageRig rig = full_rig(model);
    const GrowthSchedule schedule = schedule_for(model, rig);
    const double t = 0.5 * schedule.end_time();
    std::vector<float> lengths(4), radii(4);
    schedule.evaluate(t, lengths, radii, {});
    std::vector<float> transforms(rig.cages.size() * growth_transform_floats);
    std::vector<float> normal_transforms(rig.cages.size() * growth_normal_floats);
    schedule.cage_transforms(lengths, radii, rig.rest_vertices, transforms, normal_transforms);
    const Grown g = grow_rest(model, rig, schedule, t);
    int checked = 0;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        const std::uint32_t c = schedule.vertex_cages()[v];
        if (c == GrowthSchedule::no_cage) continue;
        const float* A = transforms.data() + growth_transform_floats * c;
        const glm::vec3 n = model.mesh.normals[v];
        // Two tangents: they map by A's linear part and stay orthogonal to the new normal.
        const glm::vec3 helper = std::abs(n.x) < 0.9f ? glm::vec3(1, 0, 0) : glm::vec3(0, 1, 0);
        const glm::vec3 t1 = glm::normalize(glm::cross(n, helper)), t2 = glm::cross(n, t1);
        const glm::vec3 n_grown = at(g.normals, v);
        EXPECT_NEAR(glm::length(n_grown), 1.0f, 1e-5f);
        for (const glm::vec3& tangent : {t1, t2}) {
            glm::vec3 mapped;
            for (int i = 0; i < 3; ++i)
                mapped[i] =
                    A[4 * i] * tangent.x + A[4 * i + 1] * tangent.y + A[4 * i + 2] * tangent.z;
            if (glm::length(mapped) < 1e-3f) continue;
            EXPECT_NEAR(glm::dot(glm::normalize(mapped), n_grown), 0.0f, 1e-4f) << "vertex " << v;
            ++checked;
        }
    }
    EXPECT_GT(checked, 100);
}

TEST(Growth, NeedsEveryBranchInItsOwnCage) {
    const TreeModel model = test::preset_tree("apple", 0.2f);
    CageRigOptions options;
    options.depth = 2;
    const CageRig rig = std::move(*build_cage_rig(model, options));
    Result<GrowthSchedule> schedule = GrowthSchedule::build(model, rig, {});
    ASSERT_FALSE(schedule.ok());
    EXPECT_NE(schedule.error().message.find("depth 4"), std::string::npos)
        << schedule.error().message;
}

TEST(Growth, BadSettingsAndJobsAreRefused) {
    const TreeModel model = test::small_tree();
    const CageRig rig = full_rig(model);
    auto message = [&](GrowthSettings s) {
        Result<GrowthSchedule> schedule = GrowthSchedule::build(model, rig, s);
        return schedule ? std::string() : schedule.error().message;
    };
    GrowthSettings s;
    s.growth_seconds = -1.0f;
    EXPECT_NE(message(s).find("growth.growth_seconds"), std::string::npos);
    s = {};
    s.steepness = std::nanf("");
    EXPECT_NE(message(s).find("growth.steepness"), std::string::npos);
    s = {};
    s.seedling_fraction = 1.0f;
    EXPECT_NE(message(s).find("growth.seedling_fraction"), std::string::npos);
    s = {};
    s.pipe_exponent = 0.5f;
    EXPECT_NE(message(s).find("growth.pipe_exponent"), std::string::npos);

    const GrowthSchedule schedule = schedule_for(model, rig);
    std::vector<float> positions(3 * model.mesh.vertex_count()), out(positions.size());
    std::vector<float> transforms(rig.cages.size() * growth_transform_floats);
    GrowthJob job;
    job.positions_in = positions;
    job.vertex_cages = schedule.vertex_cages();
    job.cage_transforms = transforms;
    job.positions_out = std::span<float>(out).first(out.size() - 3);
    EXPECT_FALSE(job.Validate().ok());
    job.positions_out = out;
    EXPECT_TRUE(job.Validate().ok());
    job.cage_transforms = std::span<const float>(transforms).first(5);
    EXPECT_FALSE(job.Validate().ok());
    job.cage_transforms = transforms;
    std::vector<float> shared(positions.size() + 3);  // output overlapping the input partly
    job.positions_in = std::span<const float>(shared).first(positions.size());
    job.positions_out = std::span<float>(shared).subspan(3);
    EXPECT_FALSE(job.Validate().ok());
    job.positions_out = std::span<float>(shared).first(positions.size());  // in place is fine
    EXPECT_TRUE(job.Validate().ok());
}

}  // namespace
}  // namespace treecage
