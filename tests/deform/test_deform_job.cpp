// The per-frame deformer job: deterministic for any thread count, allocation-free, normals that
// follow the deformation (checked against the cofactor of its Jacobian), and clear errors.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <map>
#include <new>
#include <span>
#include <tuple>
#include <utility>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/mat3x3.hpp>

#include "test_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/generator.hpp"

// AddressSanitizer owns malloc and operator new: under it the counting replacements below are
// left out (they would run before its shadow memory exists) and the allocation test is skipped.
#if defined(__SANITIZE_ADDRESS__)
#define TREECAGE_TEST_UNDER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define TREECAGE_TEST_UNDER_ASAN 1
#endif
#endif

// ---- Counting every heap allocation of this process while `counting` is set: operator new in
// all its forms, and malloc/calloc/realloc (so the OpenMP runtime is seen too).
namespace {
std::atomic<bool> counting{false};
std::atomic<long> allocations{0};
[[maybe_unused]] void note_allocation() {
    if (counting.load(std::memory_order_relaxed))
        allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

#if !defined(TREECAGE_TEST_UNDER_ASAN)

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
#endif  // !TREECAGE_TEST_UNDER_ASAN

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
          bool with_normals = true, DeformPath path = DeformPath::best) {
    Frame frame;
    frame.positions.assign(3 * binding.vertex_count(), -1.0f);
    if (with_normals) frame.normals.assign(3 * binding.vertex_count(), -1.0f);
    DeformJob job;
    job.binding = &binding;
    job.controls = controls;
    job.positions = frame.positions;
    job.normals = frame.normals;
    job.threads = threads;
    job.path = path;
    const Status status = job.Run();
    EXPECT_TRUE(status) << status.error().message;
    return frame;
}

bool same_bits(std::span<const float> a, std::span<const float> b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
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
#if defined(TREECAGE_TEST_UNDER_ASAN)
    GTEST_SKIP() << "allocations are counted by replacing malloc, which AddressSanitizer owns";
#endif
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

// At rest the normal map is the identity, and the unit rest normals come back bit for bit; so do
// the normals of every vertex whose chain of cages does not move (here: all but the subtree of
// one local cage whose own controls move).
TEST(DeformJob, NormalsAtRestAreTheRestNormals) {
    const TreeModel model = apple(0.3f);
    const Binding binding = bind(model.mesh, model, 2, 1, 0.2f);
    auto unit = [&](std::size_t v) {
        const glm::vec3 n = model.mesh.normals[v];
        return n / glm::length(n);
    };
    std::vector<float> controls(3 * binding.control_count(), 0.0f);
    const Frame frame = run(binding, controls, 2);
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        ASSERT_LT(glm::distance(at(frame.normals, v), model.mesh.normals[v]), 1e-6f)
            << "vertex " << v;
        ASSERT_EQ(at(frame.normals, v), unit(v)) << "vertex " << v;
    }
    const BoundCage& local = binding.cages()[1];
    for (std::uint32_t k = 0; k < local.vertex_count; ++k)
        controls[3 * (local.first_control + k)] = 0.05f * tree_height(model) * float(k % 3);
    const Frame moved = run(binding, controls, 2);
    std::size_t still = 0, turned = 0;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        if (at(moved.positions, v) == at(frame.positions, v)) {
            ++still;
            ASSERT_EQ(at(moved.normals, v), unit(v)) << "vertex " << v;
        } else if (angle_degrees(at(moved.normals, v), unit(v)) > 1.0f) {
            ++turned;
        }
    }
    EXPECT_GT(still, model.mesh.vertex_count() / 2);
    EXPECT_GT(turned, 0u);  // the local cage's subtree did turn
}

// The angle between two directions, accurate for small angles too (acos of a float dot
// product cannot resolve less than ~0.02°).
float precise_angle_degrees(glm::vec3 a, glm::vec3 b) {
    const glm::dvec3 u(a), w(b);
    return float(std::atan2(glm::length(glm::cross(u, w)), glm::dot(u, w)) * 180.0 /
                 3.14159265358979);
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

// A rigid motion of every cage: J = R everywhere, the normals turn by R (to the gradients'
// accuracy: the weights' gradients reproduce R − I only as well as they are computed).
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
    std::vector<float> errors;
    for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v)
        errors.push_back(
            precise_angle_degrees(at(frame.normals, v), rotation * model.mesh.normals[v]));
    const Percentiles error = percentiles(errors);
    std::printf("rigid motion: normal vs R·n: median %.5f°, 99%% %.5f°, max %.5f°\n",
                double(error.median), double(error.p99), double(error.max));
    EXPECT_LT(error.max, 0.04f);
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

// How far a point is past the surface of a branch's parent, in parent radii: (distance to the
// junction polyline − radius) / radius, least over its segments (the collar blends over
// 0 … seam width).
float radii_past_parent(const std::vector<SkeletonPoint>& junction, glm::vec3 p) {
    float least = std::numeric_limits<float>::max();
    for (std::size_t i = 0; i + 1 < junction.size(); ++i) {
        const glm::vec3 a = junction[i].position, b = junction[i + 1].position;
        const float t = std::clamp(glm::dot(p - a, b - a) / glm::dot(b - a, b - a), 0.0f, 1.0f);
        const float r = junction[i].radius + t * (junction[i + 1].radius - junction[i].radius);
        least = std::min(least, (glm::distance(p, a + t * (b - a)) - r) / r);
    }
    return least;
}

// The reference for a normal under a deformation φ: cof(∇φ)·n. The Jacobian comes from finite
// differences of the deformed positions of three probe vertices beside each vertex (isolated
// vertices of the same branch, bound like the others). The deformer applies the same rule with
// the weights' gradients of the vertex's block (at the block's centroid, or at the vertex in a
// fine block): it holds for the rest normals on the surface and for those leaning off it
// (analytic normals of coarse twigs) alike. The collar rows are the limb vertices in the seam
// collar's blend (0 to 2 parent radii past the parent's surface), where the blend of two fields
// turns fastest.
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
            CageRigOptions rig_options;
            rig_options.depth = 2;
            rig_options.segments = 2;
            const Result<CageRig> rig = build_cage_rig(model, rig_options);
            ASSERT_TRUE(rig) << rig.error().message;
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
            std::vector<float> smooth_errors, leaning_errors, all_errors, collar_errors;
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
                const std::int32_t cage = rig->branch_cage[model.mesh.branch_ids[v]];
                if (cage > 0 && rig->cages[std::size_t(cage)].junction.size() >= 2) {
                    const float past = radii_past_parent(rig->cages[std::size_t(cage)].junction,
                                                         model.mesh.positions[v]);
                    if (past > 0.0f && past < 2.0f) collar_errors.push_back(error);
                }
            }
            const Percentiles all = percentiles(all_errors);
            const Percentiles smooth = percentiles(smooth_errors);
            const Percentiles leaning = percentiles(leaning_errors);
            const Percentiles collar = percentiles(collar_errors);
            std::printf(
                "%s, seam width %.0f: normal vs cof(J)·n, all %zu vertices: median %.3f°, 99%% "
                "%.3f°, "
                "max %.3f°\n"
                "  rest normal within 5° of the surface's (%zu): median %.3f°, 99%% %.3f°, max "
                "%.3f°\n"
                "  rest normal leaning off the surface (%zu): median %.3f°, 99%% %.3f°, max "
                "%.3f°\n"
                "  limb vertices 0-2 parent radii past the parent's surface (%zu): median %.3f°, "
                "99%% %.3f°, max %.3f°\n",
                which, double(seam_width), all.count, double(all.median), double(all.p99),
                double(all.max), smooth.count, double(smooth.median), double(smooth.p99),
                double(smooth.max), leaning.count, double(leaning.median), double(leaning.p99),
                double(leaning.max), collar.count, double(collar.median), double(collar.p99),
                double(collar.max));
            // Measured: apple 0.000° / 0.07° / 0.73° (3.0° with the collar: the blend turns
            // within two parent radii), small_tree 0.000° / 0.27° / 0.74°; the reference's own
            // one-sided finite differences (a thousandth of the height) are part of it. (Before,
            // with surface frames: apple 0.07° / 17.4° / 31.9°, small_tree 0.22° / 4.3° / 5.2°.)
            const bool apple_tree = std::string(which) == "apple";
            EXPECT_LT(all.median, 0.02f) << which;
            EXPECT_LT(all.p99, 0.5f) << which;
            EXPECT_LT(all.max, seam_width == 0.0f ? 1.5f : 5.0f) << which;
            EXPECT_LT(leaning.p99, 0.5f) << which;
            EXPECT_LT(collar.max, seam_width == 0.0f ? 1.0f : 5.0f) << which;
            EXPECT_GE(collar.count, 10u) << which;
            if (apple_tree) {
                EXPECT_LT(smooth.max, 1.0f);
            }
        }
}

// ---- Normals of simple surfaces with known normals, bound to one box cage (a one-cage rig:
// every vertex on branch 0, the paper's equation (1) with nothing to blend). Under an affine map
// A of the cage the mesh moves by A (linear precision), and the exact normal of the deformed
// surface is cof(A)·n.

Binding bind_in_box(const Mesh& mesh) {
    std::vector<std::uint32_t> all(mesh.vertex_count());
    for (std::uint32_t v = 0; v < all.size(); ++v)
        all[v] = v;
    const Result<OrientedBox> box = fit_oriented_box(mesh.positions, all, glm::vec3(0.0f),
                                                     glm::vec3(0.0f, 0.0f, 1.0f), 0.05f, "test");
    EXPECT_TRUE(box) << box.error().message;
    CageRig rig;
    Cage cage;
    cage.box = *box;
    cage.vertex_count = std::uint32_t(box_cage_vertex_count(1));
    cage.triangles.resize(3 * box_cage_triangle_count(1));
    rig.rest_vertices.resize(3 * cage.vertex_count);
    box_cage_mesh(*box, 1, rig.rest_vertices, cage.triangles);
    rig.cages.push_back(cage);
    rig.branch_cage = {0};
    BindOptions options;
    options.seam_width = 0.0f;
    Result<Binding> binding = build_binding(mesh, rig, options);
    EXPECT_TRUE(binding) << binding.error().message;
    return std::move(*binding);
}

// Controls that move every cage vertex by p ↦ A p + shift.
std::vector<float> affine_controls(const Binding& binding, const glm::mat3& a, glm::vec3 shift) {
    const std::span<const float> rest = binding.cage_rest_positions();
    std::vector<float> targets(rest.size()), controls(rest.size());
    for (std::size_t i = 0; i < rest.size(); i += 3) {
        const glm::vec3 p = a * glm::vec3(rest[i], rest[i + 1], rest[i + 2]) + shift;
        targets[i] = p.x;
        targets[i + 1] = p.y;
        targets[i + 2] = p.z;
    }
    controls_from_cage_positions(binding, targets, controls);
    return controls;
}

// A stretch, a shear and a turn: far from a rigid motion (normals turn by up to ~40°).
glm::mat3 anisotropic_map() {
    glm::mat3 a(1.0f);
    a[0] = {1.7f, 0.0f, 0.2f};  // columns
    a[1] = {0.5f, 0.8f, 0.0f};
    a[2] = {0.0f, 0.3f, 1.3f};
    return glm::mat3(glm::rotate(glm::mat4(1.0f), 0.4f, glm::vec3(0, 0, 1))) * a;
}

// A unit icosphere subdivided `levels` times, normals = positions. Its first 12 vertices (the
// icosahedron's) have 5 neighbours, every other one 6.
Mesh icosphere(int levels) {
    Mesh mesh;
    const float t = (1.0f + std::sqrt(5.0f)) / 2.0f;
    for (glm::vec3 p :
         {glm::vec3(-1, t, 0), glm::vec3(1, t, 0), glm::vec3(-1, -t, 0), glm::vec3(1, -t, 0),
          glm::vec3(0, -1, t), glm::vec3(0, 1, t), glm::vec3(0, -1, -t), glm::vec3(0, 1, -t),
          glm::vec3(t, 0, -1), glm::vec3(t, 0, 1), glm::vec3(-t, 0, -1), glm::vec3(-t, 0, 1)})
        mesh.positions.push_back(glm::normalize(p));
    mesh.indices = {0, 11, 5,  0, 5,  1, 0, 1, 7, 0, 7,  10, 0, 10, 11, 1, 5, 9, 5, 11,
                    4, 11, 10, 2, 10, 7, 6, 7, 1, 8, 3,  9,  4, 3,  4,  2, 3, 2, 6, 3,
                    6, 8,  3,  8, 9,  4, 9, 5, 2, 4, 11, 6,  2, 10, 8,  6, 7, 9, 8, 1};
    for (int level = 0; level < levels; ++level) {
        std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> midpoint;
        auto middle = [&](std::uint32_t a, std::uint32_t b) {
            const auto key = std::minmax(a, b);
            auto [it, inserted] = midpoint.try_emplace({key.first, key.second}, 0u);
            if (inserted) {
                it->second = std::uint32_t(mesh.positions.size());
                mesh.positions.push_back(glm::normalize(mesh.positions[a] + mesh.positions[b]));
            }
            return it->second;
        };
        std::vector<std::uint32_t> finer;
        for (std::size_t i = 0; i < mesh.indices.size(); i += 3) {
            const std::uint32_t a = mesh.indices[i], b = mesh.indices[i + 1],
                                c = mesh.indices[i + 2];
            const std::uint32_t ab = middle(a, b), bc = middle(b, c), ca = middle(c, a);
            finer.insert(finer.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
        }
        mesh.indices = std::move(finer);
    }
    mesh.normals = mesh.positions;
    mesh.branch_ids.assign(mesh.positions.size(), 0);
    return mesh;
}

// An open tube along z: `sides` vertices per ring plus a UV-seam copy of the first, `rings`
// rings, quads split along one diagonal, analytic (radial) normals.
Mesh tube(std::uint32_t sides, std::uint32_t rings, float radius, float length) {
    Mesh mesh;
    const std::uint32_t row = sides + 1;
    for (std::uint32_t j = 0; j < rings; ++j)
        for (std::uint32_t i = 0; i <= sides; ++i) {
            const float angle = 2.0f * 3.14159265f * float(i % sides) / float(sides);
            const glm::vec3 radial(std::cos(angle), std::sin(angle), 0.0f);
            mesh.positions.push_back(radius * radial +
                                     glm::vec3(0, 0, length * float(j) / float(rings - 1)));
            mesh.normals.push_back(radial);
        }
    for (std::uint32_t j = 0; j + 1 < rings; ++j)
        for (std::uint32_t i = 0; i < sides; ++i) {
            const std::uint32_t a = j * row + i, b = a + 1, c = a + row + 1, d = a + row;
            mesh.indices.insert(mesh.indices.end(), {a, b, c, a, c, d});
        }
    mesh.branch_ids.assign(mesh.positions.size(), 0);
    return mesh;
}

// Angles between the deformed normals and cof(A)·n, per vertex; and the largest distance of a
// deformed position from A p + shift (the binding's float precision, which bounds how exactly
// any normal rule can follow).
std::vector<float> affine_normal_errors(const Mesh& mesh, const Binding& binding,
                                        const glm::mat3& a, int threads,
                                        float* position_error = nullptr) {
    const glm::vec3 shift = {0.3f, -0.2f, 0.5f};
    const std::vector<float> controls = affine_controls(binding, a, shift);
    const Frame frame = run(binding, controls, threads);
    const glm::mat3 cofactor = glm::determinant(a) * glm::transpose(glm::inverse(a));
    std::vector<float> errors;
    float worst = 0.0f;
    for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
        errors.push_back(precise_angle_degrees(at(frame.normals, v), cofactor * mesh.normals[v]));
        worst =
            std::max(worst, glm::distance(at(frame.positions, v), a * mesh.positions[v] + shift));
    }
    if (position_error != nullptr) *position_error = worst;
    return errors;
}

// An affine map A of the cage: J = A at every vertex (linear precision), so every normal, end
// rings included, maps by cof(A) to the gradients' accuracy.
TEST(DeformJob, NormalsOfAnAffinelyMappedTubeAreExact) {
    const std::uint32_t sides = 24, rings = 40;
    const float length = 6.0f;
    const Mesh mesh = tube(sides, rings, 1.0f, length);
    const Binding binding = bind_in_box(mesh);
    const glm::mat3 a = anisotropic_map();
    float position_error = 0.0f;
    const std::vector<float> errors = affine_normal_errors(mesh, binding, a, 2, &position_error);
    float turned = 0.0f;
    const glm::mat3 cofactor = glm::determinant(a) * glm::transpose(glm::inverse(a));
    for (std::size_t v = 0; v < mesh.vertex_count(); ++v)
        turned = std::max(turned, angle_degrees(mesh.normals[v], cofactor * mesh.normals[v]));
    const Percentiles error = percentiles(errors);
    std::printf(
        "tube: positions within %.2g; normal vs cof(A)·n: median %.6f°, max %.6f°; the map turns "
        "normals by up to %.1f°\n",
        double(position_error), double(error.median), double(error.max), double(turned));
    EXPECT_LT(position_error, 1e-4f);
    EXPECT_LT(error.max, 0.005f);
    EXPECT_GT(turned, 20.0f);  // the map does turn the normals: the test can tell
}

TEST(DeformJob, NormalsOfAnAffinelyMappedSphereFollowCofactor) {
    const Mesh mesh = icosphere(3);
    const Binding binding = bind_in_box(mesh);
    const glm::mat3 a = anisotropic_map();
    const std::vector<float> errors = affine_normal_errors(mesh, binding, a, 1);
    const Percentiles all = percentiles(errors);
    std::printf("icosphere: normal vs cof(A)·n, all %zu: median %.6f°, 99%% %.6f°, max %.6f°\n",
                all.count, double(all.median), double(all.p99), double(all.max));
    EXPECT_LT(all.max, 0.005f);
    // Any thread count gives the same bits.
    const std::vector<float> controls = affine_controls(binding, a, {});
    const Frame one = run(binding, controls, 1), three = run(binding, controls, 3);
    EXPECT_EQ(one.normals, three.normals);
    EXPECT_EQ(one.positions, three.positions);
}

// Every DeformPath on 1 and 2 threads gives the same bits, positions and normals. The plain
// reference path computes each chunk's normals in a pass of their own after its positions, with
// the baseline instructions; the others interleave positions and normals block by block, and the
// best (AVX-512 where the processor has it) and AVX2 paths move the data with their own permutes.
// The meshes cover coarse blocks (one gradient per block, the long tube) and fine ones (a gradient
// per vertex: the apple's collars and coarse twigs), groups that span two chunks of 16384 vertices,
// runs that start inside a block of 8 (the apple's branches), a last block with fewer than 8
// vertices, and chains longer than the paths' per-run table of broadcast controls (128: the small
// tree with S = 16, whose limbs have 2 × 68 controls), which are then looked up control by control.
TEST(DeformJob, EveryPathGivesTheSameBits) {
    const Mesh long_tube = tube(37, 1101, 0.5f, 40.0f);
    ASSERT_GT(long_tube.vertex_count(), 2u * 16384u);
    ASSERT_NE(long_tube.vertex_count() % Binding::lanes, 0u);
    const Binding tube_binding = bind_in_box(long_tube);
    const TreeModel model = apple(0.3f);
    ASSERT_NE(model.mesh.vertex_count() % Binding::lanes, 0u);
    const Binding tree_binding = bind(model.mesh, model, 2, 1, 0.2f);
    const Mesh sphere = icosphere(3);
    const Binding sphere_binding = bind_in_box(sphere);
    const TreeModel small = test::small_tree();
    const Binding long_chains = bind(small.mesh, small, 2, 16, 0.2f);
    ASSERT_GT(long_chains.max_weights_per_vertex(), 128u);
    const std::tuple<const char*, const Binding*, const Mesh*, float> cases[] = {
        {"tube", &tube_binding, &long_tube, 40.0f},
        {"apple", &tree_binding, &model.mesh, tree_height(model)},
        {"icosphere", &sphere_binding, &sphere, 2.0f},
        {"small tree, S = 16", &long_chains, &small.mesh, tree_height(small)}};
    for (const auto& [name, binding, mesh, size] : cases) {
        // Every cage vertex moved on its own: not an affine map.
        const std::vector<float> controls = busy_controls(*binding, size);
        const Frame reference = run(*binding, controls, 1, true, DeformPath::reference);
        for (DeformPath path :
             {DeformPath::best, DeformPath::avx2, DeformPath::portable, DeformPath::reference})
            for (int threads : {1, 2}) {
                const Frame frame = run(*binding, controls, threads, true, path);
                EXPECT_TRUE(same_bits(frame.positions, reference.positions))
                    << name << ", path " << int(path) << ", " << threads << " threads";
                EXPECT_TRUE(same_bits(frame.normals, reference.normals))
                    << name << ", path " << int(path) << ", " << threads << " threads";
            }
        // The positions are the binding's own sums (rest + Σ weight · control, in double): the
        // long chains are checked against something other than the paths' shared code.
        double worst = 0.0;
        std::vector<std::uint32_t> indices(binding->max_weights_per_vertex());
        std::vector<float> weights(indices.size());
        for (std::uint32_t v = 0; v < binding->vertex_count(); ++v) {
            std::array<float, 3> rest;
            binding->rest_position(v, rest);
            const std::size_t n = binding->vertex_weights(v, indices, weights);
            for (int c = 0; c < 3; ++c) {
                double x = rest[c];
                for (std::size_t i = 0; i < n; ++i)
                    x += double(weights[i]) * double(controls[3 * std::size_t{indices[i]} + c]);
                worst = std::max(worst, std::abs(x - double(reference.positions[3 * v + c])));
            }
        }
        EXPECT_LT(worst, 1e-5 * double(size)) << name;
        // The normals did turn (the comparison is not between rest normals), and stay unit.
        float turned = 0.0f, off_unit = 0.0f;
        for (std::size_t v = 0; v < mesh->vertex_count(); ++v) {
            turned = std::max(turned, angle_degrees(at(reference.normals, v), mesh->normals[v]));
            off_unit = std::max(off_unit, std::abs(glm::length(at(reference.normals, v)) - 1.0f));
        }
        EXPECT_GT(turned, 5.0f) << name;
        EXPECT_LT(off_unit, 1e-5f) << name;
    }
}

// Both outputs' stores depend on their alignment and on DeformJob::stores (whole blocks streamed
// in 32- or 16-byte pieces, or plain stores); the values must not, with normals or without, on
// any path.
TEST(DeformJob, OutputsDoNotDependOnTheirAlignmentOrStores) {
    const Mesh mesh = tube(24, 61, 1.0f, 6.0f);
    const Binding binding = bind_in_box(mesh);
    const std::vector<float> controls = busy_controls(binding, 6.0f);
    const Frame expected = run(binding, controls, 1, true, DeformPath::reference);
    // Offsets from a 64-byte aligned float of each storage.
    constexpr std::size_t offsets = 16;
    std::vector<float> normal_storage(expected.normals.size() + 2 * offsets);
    std::vector<float> position_storage(expected.positions.size() + 2 * offsets);
    const auto aligned = [](std::vector<float>& storage) {
        const auto address = reinterpret_cast<std::uintptr_t>(storage.data());
        return std::span<float>(storage).subspan((64 - address % 64) % 64 / sizeof(float));
    };
    for (const DeformPath path : {DeformPath::best, DeformPath::avx2, DeformPath::portable})
        for (const OutputStores stores :
             {OutputStores::streaming, OutputStores::cached, OutputStores::automatic}) {
            for (const bool with_normals : {true, false}) {
                for (std::size_t offset = 0; offset < offsets; ++offset) {
                    // Positions and normals at different offsets, so that every pair of alignments
                    // of the two arrays (mod 64 bytes, in floats) is met.
                    const std::size_t position_offset = (3 * offset) % offsets;
                    std::fill(position_storage.begin(), position_storage.end(), -1.0f);
                    DeformJob job;
                    job.binding = &binding;
                    job.controls = controls;
                    job.positions = aligned(position_storage)
                                        .subspan(position_offset, expected.positions.size());
                    if (with_normals)
                        job.normals =
                            aligned(normal_storage).subspan(offset, expected.normals.size());
                    job.threads = 1;
                    job.path = path;
                    job.stores = stores;
                    ASSERT_TRUE(job.Run());
                    EXPECT_TRUE(same_bits(job.positions, expected.positions))
                        << "positions at " << position_offset
                        << " floats past a 64-byte aligned address"
                        << (with_normals ? ", with normals" : ", positions alone") << ", stores "
                        << int(stores) << ", path " << int(path);
                    if (with_normals) {
                        EXPECT_EQ(std::memcmp(job.normals.data(), expected.normals.data(),
                                              expected.normals.size() * sizeof(float)),
                                  0)
                            << "normals at " << offset
                            << " floats past a 64-byte aligned address, stores " << int(stores)
                            << ", path " << int(path);
                    }
                }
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
