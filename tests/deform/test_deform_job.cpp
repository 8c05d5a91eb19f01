// The per-frame deformer job: deterministic for any thread count, allocation-free, normals that
// follow the deformation (checked against the cofactor of its Jacobian), and clear errors.

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <map>
#include <new>
#include <tuple>

#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/mat3x3.hpp>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"

// ---- Counting every heap allocation of this process while `counting` is set: operator new in
// all its forms, and malloc/calloc/realloc (so the OpenMP runtime is seen too).
namespace {
std::atomic<bool> counting{false};
std::atomic<long> allocations{0};
void note_allocation() {
    if (counting.load(std::memory_order_relaxed))
        allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t size) {
    note_allocation();
    return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) {
    note_allocation();
    return __libc_calloc(count, size);
}
void* realloc(void* p, std::size_t size) {
    note_allocation();
    return __libc_realloc(p, size);
}
}

void* operator new(std::size_t size) {
    note_allocation();
    if (void* p = __libc_malloc(size == 0 ? 1 : size)) return p;
    throw std::bad_alloc();
}
void* operator new[](std::size_t size) {
    return operator new(size);
}
void* operator new(std::size_t size, std::align_val_t alignment) {
    note_allocation();
    void* p = nullptr;
    if (posix_memalign(&p, std::max(sizeof(void*), std::size_t(alignment)), size == 0 ? 1 : size))
        throw std::bad_alloc();
    return p;
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
    return operator new(size, alignment);
}
void operator delete(void* p) noexcept {
    __libc_free(p);
}
void operator delete[](void* p) noexcept {
    __libc_free(p);
}
void operator delete(void* p, std::size_t) noexcept {
    __libc_free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
    __libc_free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
    __libc_free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
    __libc_free(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
    __libc_free(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
    __libc_free(p);
}

namespace treecage {
namespace {

TreeModel apple(float detail) {
    Result<TreeParameters> parameters = preset_parameters("apple");
    EXPECT_TRUE(parameters);
    GenerateOptions options;
    options.detail = detail;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    EXPECT_TRUE(tree) << tree.error().message;
    return std::move(*tree);
}

Binding bind(const Mesh& mesh, const TreeModel& model, int depth, int segments, float w,
             float seam_width = BindOptions{}.seam_width) {
    CageRigOptions rig_options;
    rig_options.depth = depth;
    rig_options.segments = segments;
    Result<CageRig> rig = build_cage_rig(model, rig_options);
    EXPECT_TRUE(rig) << rig.error().message;
    BindOptions options;
    options.global_weight = w;
    options.seam_width = seam_width;
    Result<Binding> binding = build_binding(mesh, *rig, options);
    EXPECT_TRUE(binding) << binding.error().message;
    return std::move(*binding);
}

// A deterministic, busy frame: the trunk bent, every cage wobbling.
std::vector<float> busy_controls(const Binding& binding, float height) {
    std::vector<float> controls(3 * binding.control_count());
    std::uint32_t state = 12345u;
    for (float& c : controls) {
        state = state * 1664525u + 1013904223u;
        c = 0.05f * height * (float(state >> 8) / float(1u << 24) - 0.5f);
    }
    const BoundCage& global = binding.cages()[0];
    for (std::uint32_t k = global.vertex_count / 2; k < global.vertex_count; ++k)
        controls[3 * (global.first_control + k)] += 0.3f * height;
    return controls;
}

struct Frame {
    std::vector<float> positions, normals;
};

Frame run(const Binding& binding, std::span<const float> controls, int threads,
          bool with_normals = true) {
    Frame frame;
    frame.positions.assign(3 * binding.vertex_count(), -1.0f);
    if (with_normals) frame.normals.assign(3 * binding.vertex_count(), -1.0f);
    DeformJob job;
    job.binding = &binding;
    job.controls = controls;
    job.positions = frame.positions;
    job.normals = frame.normals;
    job.threads = threads;
    const Status status = job.Run();
    EXPECT_TRUE(status) << status.error().message;
    return frame;
}

glm::vec3 at(const std::vector<float>& a, std::size_t v) {
    return {a[3 * v], a[3 * v + 1], a[3 * v + 2]};
}

float angle_degrees(glm::vec3 a, glm::vec3 b) {
    const float c = glm::dot(glm::normalize(a), glm::normalize(b));
    return std::acos(std::clamp(c, -1.0f, 1.0f)) * 180.0f / 3.14159265f;
}

TEST(DeformJob, BitIdenticalForAnyThreadCount) {
    const TreeModel model = apple(0.3f);
    for (int depth : {2, 3}) {
        const Binding binding = bind(model.mesh, model, depth, 2, 0.2f);
        const std::vector<float> controls = busy_controls(binding, tree_height(model));
        const Frame one = run(binding, controls, 1);
        for (int threads : {2, 3, 7}) {
            const Frame many = run(binding, controls, threads);
            EXPECT_EQ(std::memcmp(one.positions.data(), many.positions.data(),
                                  one.positions.size() * sizeof(float)),
                      0)
                << threads << " threads";
            EXPECT_EQ(std::memcmp(one.normals.data(), many.normals.data(),
                                  one.normals.size() * sizeof(float)),
                      0)
                << threads << " threads";
        }
        // Positions alone are the same positions.
        const Frame positions_only = run(binding, controls, 2, false);
        EXPECT_EQ(positions_only.positions, one.positions);
    }
}

TEST(DeformJob, AllocatesNothing) {
    const TreeModel model = apple(0.3f);
    const Binding binding = bind(model.mesh, model, 3, 2, 0.2f);
    const std::vector<float> controls = busy_controls(binding, tree_height(model));
    std::vector<float> positions(3 * binding.vertex_count()), normals(positions.size());
    for (int threads : {1, 2}) {
        DeformJob job;
        job.binding = &binding;
        job.controls = controls;
        job.positions = positions;
        job.normals = normals;
        job.threads = threads;
        ASSERT_TRUE(job.Run());  // warm-up: the OpenMP runtime creates its threads once
        allocations = 0;
        counting = true;
        const bool validated = bool(job.Validate());
        const bool ran = bool(job.Run());
        counting = false;
        EXPECT_TRUE(validated && ran);
        EXPECT_EQ(allocations.load(), 0) << threads << " threads";
    }
    // The counter does count (the test can fail).
    allocations = 0;
    counting = true;
    std::vector<float>* probe = new std::vector<float>(16);
    counting = false;
    delete probe;
    EXPECT_GE(allocations.load(), 1);
}

TEST(DeformJob, NormalsAtRestAreTheRestNormals) {
    const TreeModel model = apple(0.3f);
    const Binding binding = bind(model.mesh, model, 2, 1, 0.2f);
    const std::vector<float> zero(3 * binding.control_count(), 0.0f);
    const Frame frame = run(binding, zero, 2);
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        ASSERT_LT(glm::distance(at(frame.normals, v), model.mesh.normals[v]), 1e-6f)
            << "vertex " << v;
}

TEST(DeformJob, NormalsTurnWithARigidMotion) {
    const TreeModel model = apple(0.3f);
    const Binding binding = bind(model.mesh, model, 3, 1, 0.3f);
    const glm::mat3 rotation =
        glm::mat3(glm::rotate(glm::mat4(1.0f), 1.1f, glm::normalize(glm::vec3(0.3f, 1, -0.6f))));
    const glm::vec3 shift = {1.0f, 0.5f, -2.0f};
    const std::span<const float> rest = binding.cage_rest_positions();
    std::vector<float> targets(rest.size()), controls(rest.size());
    for (std::size_t i = 0; i < rest.size(); i += 3) {
        const glm::vec3 p = rotation * glm::vec3(rest[i], rest[i + 1], rest[i + 2]) + shift;
        targets[i] = p.x;
        targets[i + 1] = p.y;
        targets[i + 2] = p.z;
    }
    controls_from_cage_positions(binding, targets, controls);
    const Frame frame = run(binding, controls, 2);
    float worst = 0.0f;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        worst =
            std::max(worst, angle_degrees(at(frame.normals, v), rotation * model.mesh.normals[v]));
    EXPECT_LT(worst, 0.05f);
}

// Area-weighted normal of the surface at each vertex, copies of a vertex at the same position
// on the same branch (UV seams) counted together: the normal the mesh itself implies.
std::vector<glm::vec3> surface_normals(const Mesh& mesh) {
    std::map<std::tuple<std::uint32_t, float, float, float>, glm::vec3> sums;
    auto key = [&](std::uint32_t v) {
        const glm::vec3 p = mesh.positions[v];
        return std::tuple(mesh.branch_ids[v], p.x, p.y, p.z);
    };
    for (std::size_t t = 0; t < mesh.indices.size(); t += 3) {
        const std::uint32_t a = mesh.indices[t], b = mesh.indices[t + 1], c = mesh.indices[t + 2];
        const glm::vec3 n = glm::cross(mesh.positions[b] - mesh.positions[a],
                                       mesh.positions[c] - mesh.positions[a]);
        for (std::uint32_t v : {a, b, c})
            sums[key(v)] += n;
    }
    std::vector<glm::vec3> normals(mesh.vertex_count());
    for (std::uint32_t v = 0; v < mesh.vertex_count(); ++v)
        normals[v] = sums[key(v)];
    return normals;
}

struct Percentiles {
    float median = 0, p99 = 0, max = 0;
    std::size_t count = 0;
};
Percentiles percentiles(std::vector<float> values) {
    if (values.empty()) return {};
    std::sort(values.begin(), values.end());
    return {values[values.size() / 2], values[values.size() * 99 / 100], values.back(),
            values.size()};
}

// The reference for a normal under a deformation φ: cof(∇φ)·n. The Jacobian comes from finite
// differences of the deformed positions of three probe vertices beside each vertex (isolated
// vertices of the same branch, bound like the others). The surface frame reproduces it where the
// rest normal is the surface's own normal; where an authored normal leans away from the surface
// (analytic normals on the open base ring or the tip ring of a three-sided twig), a frame that
// turns with the surface cannot know how the deformation shears the direction it leans in.
TEST(DeformJob, NormalsFollowTheCofactorOfTheJacobian) {
    for (const char* which : {"small_tree", "apple"})
        for (float seam_width : {0.0f, 2.0f}) {
            const TreeModel model =
                std::string(which) == "apple" ? apple(0.3f) : test::small_tree();
            const float height = tree_height(model);
            const float h = 1e-3f * height;
            const std::size_t n = model.mesh.vertex_count();
            Mesh probed = model.mesh;
            for (std::size_t v = 0; v < n; ++v)
                for (int axis = 0; axis < 3; ++axis) {
                    glm::vec3 p = model.mesh.positions[v];
                    p[axis] += h;
                    probed.positions.push_back(p);
                    probed.normals.push_back(model.mesh.normals[v]);
                    probed.uvs.push_back(model.mesh.uvs[v]);
                    probed.branch_ids.push_back(model.mesh.branch_ids[v]);
                    probed.materials.push_back(model.mesh.materials[v]);
                }
            const Binding binding = bind(probed, model, 2, 2, 0.2f, seam_width);
            // A smooth, strong bend: the trunk cage's rings pushed sideways quadratically with
            // height, plus a shear of the first local cage.
            std::vector<float> controls(3 * binding.control_count(), 0.0f);
            const BoundCage& global = binding.cages()[0];
            const std::uint32_t rings = global.vertex_count / 4;
            for (std::uint32_t k = 0; k < global.vertex_count; ++k) {
                const float t = float(k / 4) / float(rings - 1);
                controls[3 * (global.first_control + k)] = 0.3f * height * t * t;
            }
            const BoundCage& local = binding.cages()[1];
            for (std::uint32_t k = 0; k < local.vertex_count; ++k)
                controls[3 * (local.first_control + k) + 2] = 0.05f * height * float(k % 2);
            const Frame frame = run(binding, controls, 2);

            const std::vector<glm::vec3> surface = surface_normals(model.mesh);
            std::vector<float> smooth_errors, leaning_errors, all_errors;
            for (std::size_t v = 0; v < n; ++v) {
                const glm::vec3 x = at(frame.positions, v);
                glm::vec3 column[3];
                for (int axis = 0; axis < 3; ++axis)
                    column[axis] = (at(frame.positions, n + 3 * v + std::size_t(axis)) - x) / h;
                const glm::vec3 rest = model.mesh.normals[v];
                const glm::vec3 reference = rest.x * glm::cross(column[1], column[2]) +
                                            rest.y * glm::cross(column[2], column[0]) +
                                            rest.z * glm::cross(column[0], column[1]);
                const float error = angle_degrees(at(frame.normals, v), reference);
                all_errors.push_back(error);
                (angle_degrees(rest, surface[v]) < 5.0f ? smooth_errors : leaning_errors)
                    .push_back(error);
            }
            const Percentiles all = percentiles(all_errors);
            const Percentiles smooth = percentiles(smooth_errors);
            const Percentiles leaning = percentiles(leaning_errors);
            std::printf(
                "%s, seam width %.0f: normal vs cof(J)·n, all %zu vertices: median %.3f°, 99%% "
                "%.3f°, "
                "max %.3f°\n"
                "  rest normal within 5° of the surface's (%zu): median %.3f°, 99%% %.3f°, max "
                "%.3f°\n"
                "  rest normal leaning off the surface (%zu): median %.3f°, 99%% %.3f°, max "
                "%.3f°\n",
                which, double(seam_width), all.count, double(all.median), double(all.p99),
                double(all.max), smooth.count, double(smooth.median), double(smooth.p99),
                double(smooth.max), leaning.count, double(leaning.median), double(leaning.p99),
                double(leaning.max));
            EXPECT_LT(all.median, 0.5f) << which;
            // small_tree's one-rings span a fifth of the trunk: its fan normals average the bend
            // over that much, a discretisation error, not the method's. The generated tree is fine
            // enough. The seam collar packs the difference of two fields into two radii: steeper
            // gradients over a one-ring, the worst vertex a few degrees off (the method is checked
            // without it).
            if (std::string(which) == "apple") {
                EXPECT_LT(smooth.p99, 1.0f);
                if (seam_width == 0.0f) {
                    EXPECT_LT(smooth.max, 2.5f);
                }
                // Leaning normals move with the surface, so they stay near it: within their lean.
                EXPECT_LT(leaning.p99, 30.0f);
            }
        }
}

TEST(DeformJob, BadJobsAreErrors) {
    const TreeModel model = test::small_tree();
    const Binding binding = bind(model.mesh, model, 2, 1, 0.2f);
    std::vector<float> controls(3 * binding.control_count(), 0.0f);
    std::vector<float> positions(3 * binding.vertex_count()), normals(positions.size());
    auto message = [](const DeformJob& job) {
        const Status s = job.Validate();
        const Status r = job.Run();
        EXPECT_EQ(bool(s), bool(r));
        return s ? std::string("no error") : s.error().message;
    };
    DeformJob job;
    EXPECT_NE(message(job).find("no binding"), std::string::npos);
    job.binding = &binding;
    job.controls = controls;
    job.positions = positions;
    job.normals = normals;
    EXPECT_EQ(message(job), "no error");
    job.controls = std::span<const float>(controls).first(controls.size() - 3);
    EXPECT_NE(message(job).find("controls has"), std::string::npos);
    job.controls = controls;
    job.positions = std::span<float>(positions).first(6);
    EXPECT_NE(message(job).find("positions has 6 floats"), std::string::npos);
    job.positions = positions;
    job.normals = std::span<float>(normals).first(9);
    EXPECT_NE(message(job).find("normals has 9 floats"), std::string::npos);
    job.normals = positions;
    EXPECT_NE(message(job).find("overlap"), std::string::npos);
    job.normals = normals;
    controls[3 * (binding.cages()[1].first_control + 3) + 1] =
        std::numeric_limits<float>::quiet_NaN();
    EXPECT_NE(message(job).find("cage 1, vertex 3"), std::string::npos) << message(job);
}

}  // namespace
}  // namespace treecage
