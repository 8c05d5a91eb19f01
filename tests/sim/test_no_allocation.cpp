// No step allocates: the global operator new is replaced by a counting one, and the counter must
// not move while the simulation advances, the growth maps are computed and applied, and the
// timeline produces frames.

#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "sim_fixtures.hpp"
#include "treecage/engine/timeline.hpp"
#include "treecage/sim/growth.hpp"

// These replacements pair operator new with malloc and operator delete with free, as the
// standard allows; gcc at -O1 (the sanitizer build) inlines them into library code and then
// warns that free() meets a pointer from operator new. It is the same pair, so not a mismatch.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif

namespace {
std::atomic<std::size_t> allocation_count{0};

void* counted(std::size_t size, std::size_t alignment) {
    allocation_count.fetch_add(1, std::memory_order_relaxed);
    const std::size_t rounded = (size + alignment - 1) / alignment * alignment;
    void* p = alignment <= alignof(std::max_align_t) ? std::malloc(size ? size : 1)
                                                     : std::aligned_alloc(alignment, rounded);
    if (!p) throw std::bad_alloc();
    return p;
}
}  // namespace

void* operator new(std::size_t size) {
    return counted(size, alignof(std::max_align_t));
}
void* operator new[](std::size_t size) {
    return counted(size, alignof(std::max_align_t));
}
void* operator new(std::size_t size, std::align_val_t alignment) {
    return counted(size, static_cast<std::size_t>(alignment));
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
    return counted(size, static_cast<std::size_t>(alignment));
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
    try {
        return counted(size, alignof(std::max_align_t));
    } catch (...) {
        return nullptr;
    }
}
void operator delete(void* p) noexcept {
    std::free(p);
}
void operator delete[](void* p) noexcept {
    std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
    std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
    std::free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
    std::free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
    std::free(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
    std::free(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
    std::free(p);
}

namespace treecage {
namespace {

TEST(NoAllocation, TheCounterCounts) {
    const std::size_t before = allocation_count.load();
    auto* p = new std::vector<int>(100);
    delete p;
    EXPECT_GE(allocation_count.load() - before, 2u);
}

TEST(NoAllocation, SpringStepsAllocateNothing) {
    const test::RiggedTree tree = test::rig_tree(test::preset_tree("apple"), 3);
    const WindField wind = test::make_wind(WindSettings::storm());
    for (int threads : {1, 2}) {
        SpringSimulation sim(*tree.springs, threads);
        std::vector<float> controls(3 * tree.springs->vertex_count());
        ASSERT_TRUE(sim.advance_to(0.5, wind).ok());  // warm-up: OpenMP makes its team once
        const std::size_t before = allocation_count.load();
        for (int f = 1; f <= 120; ++f) {
            const Result<std::size_t> steps = sim.advance_to(0.5 + f / 60.0, wind);
            ASSERT_TRUE(steps.ok());
            sim.write_controls(controls);
        }
        EXPECT_EQ(allocation_count.load() - before, 0u) << threads << " threads";
        EXPECT_GT(sim.step_count(), 60u);
    }
}

TEST(NoAllocation, GrowthMapsAndTheGrowthJobAllocateNothing) {
    const TreeModel model = test::small_tree();
    CageRigOptions options;
    options.depth = 3;
    const CageRig rig = std::move(*build_cage_rig(model, options));
    const GrowthSchedule schedule = std::move(*GrowthSchedule::build(model, rig, {}));
    std::vector<float> lengths(model.branches.size()), radii(model.branches.size());
    std::vector<float> transforms(rig.cages.size() * growth_transform_floats);
    std::vector<float> normal_transforms(rig.cages.size() * growth_normal_floats);
    std::vector<float> drag(rig.cages.size()), gravity(rig.cages.size());
    std::vector<float> positions(3 * model.mesh.vertex_count()), normals(positions.size());
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        for (int i = 0; i < 3; ++i) {
            positions[3 * v + i] = model.mesh.positions[v][i];
            normals[3 * v + i] = model.mesh.normals[v][i];
        }
    GrowthJob job;
    job.positions_in = positions;
    job.normals_in = normals;
    job.vertex_cages = schedule.vertex_cages();
    job.cage_transforms = transforms;
    job.cage_normal_transforms = normal_transforms;
    job.positions_out = positions;
    job.normals_out = normals;
    job.threads = 2;
    schedule.evaluate(1.0, lengths, radii, {});
    schedule.cage_transforms(lengths, radii, rig.rest_vertices, transforms, normal_transforms);
    ASSERT_TRUE(job.Run().ok());  // warm-up
    const std::size_t before = allocation_count.load();
    for (int f = 0; f < 50; ++f) {
        schedule.evaluate(0.2 * f, lengths, radii, {});
        schedule.cage_loads(lengths, radii, drag, gravity);
        schedule.cage_transforms(lengths, radii, rig.rest_vertices, transforms, normal_transforms);
        ASSERT_TRUE(job.Run().ok());
    }
    EXPECT_EQ(allocation_count.load() - before, 0u);
}

TEST(NoAllocation, TimelineFramesAllocateNothing) {
    const TreeModel model = test::preset_tree("apple");
    for (ClipKind kind : {ClipKind::wind, ClipKind::growth}) {
        TimelineSettings settings;
        settings.kind = kind;
        settings.threads = 2;
        settings.wind = WindSettings::strong();
        Result<Timeline> timeline = Timeline::create(model, settings);
        ASSERT_TRUE(timeline.ok()) << timeline.error().message;
        ASSERT_TRUE(timeline->advance_to(0.1).ok());  // warm-up
        const std::size_t before = allocation_count.load();
        for (int f = 1; f <= 30; ++f)
            ASSERT_TRUE(timeline->advance_to(0.1 + f / 30.0).ok());
        EXPECT_EQ(allocation_count.load() - before, 0u)
            << (kind == ClipKind::wind ? "wind" : "growth");
    }
}

}  // namespace
}  // namespace treecage
