// Collision diagnostics: crossing tubes are found as the right pair and near misses are not,
// junctions are not collisions, a cage edit that pushes one branch through another is found;
// the broad phase finds exactly what tracing every edge finds, whatever the threads and the
// order of the frames, and a ray with more crossings than it keeps keeps the nearest; a frame
// counts every crossing and keeps what fits; detectors with helper threads move and die cleanly;
// a storm on a dense preset collides and a breeze does not; the response removes most
// collisions without changing the motion much; the JSON report parses back; bad input is an
// error or an empty report, never a crash.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "test_support.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/deform/deform_job.hpp"
#include "treecage/engine/collisions.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/timeline.hpp"

namespace treecage {
namespace {

using test::add_tube_branch;

std::vector<float> flat_positions(const Mesh& mesh) {
    std::vector<float> out;
    out.reserve(3 * mesh.vertex_count());
    for (const glm::vec3& p : mesh.positions)
        out.insert(out.end(), {p.x, p.y, p.z});
    return out;
}

FrameCollisions check_rest(const TreeModel& model, const CollisionOptions& options = {}) {
    Result<CollisionDetector> detector = CollisionDetector::create(model, options);
    EXPECT_TRUE(detector) << (detector ? "" : detector.error().message);
    FrameCollisions frame;
    if (!detector) return frame;
    const Status s = detector->check(flat_positions(model.mesh), frame);
    EXPECT_TRUE(s) << (s ? "" : s.error().message);
    return frame;
}

// A vertical trunk (radius 0.2) with two horizontal-ish limbs of radius 0.05 from its axis.
TreeModel trunk_with_two_limbs(glm::vec3 a_base, glm::vec3 a_tip, glm::vec3 b_base, glm::vec3 b_tip,
                               int sides = 16) {
    TreeModel model;
    add_tube_branch(model, {0, 0, 0}, {0, 3, 0}, 0.2f, 0.2f, Branch::no_parent, 0.0f, sides, 7);
    add_tube_branch(model, a_base, a_tip, 0.05f, 0.05f, 0, a_base.y / 3.0f, sides, 9);
    add_tube_branch(model, b_base, b_tip, 0.05f, 0.05f, 0, b_base.y / 3.0f, sides, 9);
    return model;
}

// Expects two contacts to agree in every field, bit for bit.
void expect_same_contact(const BranchContact& c, const BranchContact& d, const std::string& where) {
    EXPECT_EQ(c.branch_a, d.branch_a) << where;
    EXPECT_EQ(c.branch_b, d.branch_b) << where;
    EXPECT_EQ(c.point, d.point) << where;
    EXPECT_EQ(c.depth, d.depth) << where;
    EXPECT_EQ(c.normal, d.normal) << where;
    EXPECT_EQ(c.crossings, d.crossings) << where;
    EXPECT_EQ(c.vertex_a, d.vertex_a) << where;
    EXPECT_EQ(c.vertex_b, d.vertex_b) << where;
    for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(c.on_a.vertices[k], d.on_a.vertices[k]) << where;
        EXPECT_EQ(c.on_a.weights[k], d.on_a.weights[k]) << where;
        EXPECT_EQ(c.on_b.vertices[k], d.on_b.vertices[k]) << where;
        EXPECT_EQ(c.on_b.weights[k], d.on_b.weights[k]) << where;
    }
}

// A contact between the two limbs of trunk_with_two_limbs(): 1 cm deep along +z, at a ring
// vertex of limb 1 and one of limb 2.
BranchContact limb_contact(const TreeModel& model) {
    BranchContact c;
    c.branch_a = 1;
    c.branch_b = 2;
    c.depth = 0.01f;
    c.normal = {0, 0, 1};
    c.vertex_a = 20;  // limb 1's ring vertices
    c.vertex_b = static_cast<std::uint32_t>(model.mesh.vertex_count() - 30);
    return c;
}

TEST(Collisions, CrossingTubesAreFoundAsTheirPair) {
    // Limb 1 runs along +x at y = 1; limb 2 falls from y = 1.5 to 0.5: they cross at (1, 1, 0).
    const TreeModel model = trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1.5f, 0}, {2, 0.5f, 0});
    const FrameCollisions frame = check_rest(model);
    ASSERT_EQ(frame.contacts.size(), 1u);
    const BranchContact& c = frame.contacts[0];
    EXPECT_EQ(c.branch_a, 1u);
    EXPECT_EQ(c.branch_b, 2u);
    EXPECT_LT(glm::length(c.point - glm::vec3(1, 1, 0)), 0.1f);
    // The axes intersect: each tube is sunk its full width into the other, at most r_a + r_b.
    EXPECT_GT(c.depth, 0.02f);
    EXPECT_LE(c.depth, 0.1f + 1e-4f);
    EXPECT_GT(c.crossings, 4u);
    EXPECT_NEAR(glm::length(c.normal), 1.0f, 1e-4f);
    EXPECT_EQ(model.mesh.branch_ids[c.vertex_a], 1u);
    EXPECT_EQ(model.mesh.branch_ids[c.vertex_b], 2u);
    EXPECT_FALSE(frame.truncated);
    EXPECT_GT(frame.rays, 0u);
}

TEST(Collisions, TubesOneMillimetreApartAreNotFound) {
    // Parallel limbs whose surfaces are 1 mm apart (axes 2·0.05 + 0.001 apart).
    const TreeModel model =
        trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1, 0.101f}, {2, 1, 0.101f});
    EXPECT_TRUE(check_rest(model).contacts.empty());
    // The same limbs 2 mm closer than touching do cross.
    const TreeModel closer =
        trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1, 0.098f}, {2, 1, 0.098f});
    const FrameCollisions frame = check_rest(closer);
    ASSERT_EQ(frame.contacts.size(), 1u);
    EXPECT_EQ(frame.contacts[0].branch_a, 1u);
    EXPECT_EQ(frame.contacts[0].branch_b, 2u);
    EXPECT_LE(frame.contacts[0].depth, 0.01f);
}

TEST(Collisions, AChildOnItsParentIsNotACollision) {
    const TreeModel tree = test::small_tree();  // limbs start inside the trunk, a twig in a limb
    EXPECT_TRUE(check_rest(tree).contacts.empty());
    // Without the junction zone the same tree reports exactly its three junctions.
    CollisionOptions no_junction;
    no_junction.junction_scale = 0.0f;
    const FrameCollisions frame = check_rest(tree, no_junction);
    ASSERT_EQ(frame.contacts.size(), 3u);
    for (const BranchContact& c : frame.contacts)
        EXPECT_EQ(tree.branches[c.branch_b].parent, static_cast<std::int32_t>(c.branch_a));
}

TEST(Collisions, PairsCrossingAtRestAreTheModelsAndCanBeLeftOut) {
    for (const char* name : {"apple", "birch"}) {
        Result<TreeParameters> parameters = preset_parameters(name);
        ASSERT_TRUE(parameters);
        GenerateOptions options;
        options.detail = 0.25f;
        options.leaves = false;
        Result<TreeModel> tree = generate_tree(*parameters, options);
        ASSERT_TRUE(tree);
        // The generator's trees do have a few branches through others at rest.
        const FrameCollisions plain = check_rest(*tree);
        CollisionOptions ignore;
        ignore.ignore_rest_pairs = true;
        Result<CollisionDetector> detector = CollisionDetector::create(*tree, ignore);
        ASSERT_TRUE(detector);
        const std::span<const BranchContact> rest = detector->rest_contacts();
        ASSERT_EQ(rest.size(), plain.contacts.size()) << name;
        for (std::size_t i = 0; i < rest.size(); ++i) {
            EXPECT_EQ(rest[i].branch_a, plain.contacts[i].branch_a);
            EXPECT_EQ(rest[i].branch_b, plain.contacts[i].branch_b);
            EXPECT_LT(rest[i].branch_a, rest[i].branch_b);
        }
        FrameCollisions frame;
        ASSERT_TRUE(detector->check(flat_positions(tree->mesh), frame));
        EXPECT_TRUE(frame.contacts.empty()) << name;
        EXPECT_GT(frame.rays, 0u);
        std::printf("%s: %zu branches, %zu pairs cross at rest\n", name, tree->branches.size(),
                    rest.size());
    }
}

TEST(Collisions, TheResultDoesNotDependOnTheThreadCount) {
    Result<TreeParameters> parameters = preset_parameters("birch");
    ASSERT_TRUE(parameters);
    GenerateOptions generate;
    generate.detail = 0.25f;
    Result<TreeModel> tree = generate_tree(*parameters, generate);  // with leaves
    ASSERT_TRUE(tree);
    CollisionOptions one, two;
    one.threads = 1;
    two.threads = 2;
    one.include_leaves = two.include_leaves = true;
    const FrameCollisions a = check_rest(*tree, one), b = check_rest(*tree, two);
    ASSERT_FALSE(a.contacts.empty());
    ASSERT_EQ(a.contacts.size(), b.contacts.size());
    EXPECT_EQ(a.crossings, b.crossings);
    for (std::size_t i = 0; i < a.contacts.size(); ++i) {
        const BranchContact &x = a.contacts[i], &y = b.contacts[i];
        EXPECT_EQ(x.branch_a, y.branch_a);
        EXPECT_EQ(x.branch_b, y.branch_b);
        EXPECT_EQ(x.point, y.point);  // bit for bit
        EXPECT_EQ(x.depth, y.depth);
        EXPECT_EQ(x.normal, y.normal);
        EXPECT_EQ(x.vertex_a, y.vertex_a);
    }
}

// Two parallel limbs 5 cm apart (surface to surface); limb 2's cage is moved toward limb 1.
FrameCollisions push_through(float push) {
    const TreeModel model =
        trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1, 0.15f}, {2, 1, 0.15f}, 12);
    Result<CageRig> rig = build_cage_rig(model, CageRigOptions{2, 1, 0.05f});
    EXPECT_TRUE(rig);
    Result<Binding> binding = build_binding(model.mesh, *rig, BindOptions{});
    EXPECT_TRUE(binding);
    std::vector<float> controls(3 * binding->control_count(), 0.0f);
    for (const BoundCage& cage : binding->cages())
        if (cage.branch == 2)
            for (std::uint32_t k = 0; k < cage.vertex_count; ++k)
                controls[3 * (cage.first_control + k) + 2] = -push;
    std::vector<float> positions(3 * model.mesh.vertex_count());
    DeformJob job;
    job.binding = &*binding;
    job.controls = controls;
    job.positions = positions;
    job.threads = 1;
    EXPECT_TRUE(job.Run());
    CollisionOptions options;
    options.ignore_rest_pairs = true;  // the junctions' rest crossings must not hide the edit
    Result<CollisionDetector> detector = CollisionDetector::create(model, options);
    EXPECT_TRUE(detector);
    EXPECT_TRUE(detector->rest_contacts().empty());
    FrameCollisions frame;
    EXPECT_TRUE(detector->check(positions, frame));
    return frame;
}

TEST(Collisions, ATubePushedThroughAnotherByACageEditIsFound) {
    EXPECT_TRUE(push_through(0.0f).contacts.empty());
    EXPECT_TRUE(push_through(0.03f).contacts.empty());  // still 2 cm apart
    const FrameCollisions shallow = push_through(0.07f), deep = push_through(0.1f);
    ASSERT_EQ(shallow.contacts.size(), 1u);
    ASSERT_EQ(deep.contacts.size(), 1u);
    EXPECT_EQ(deep.contacts[0].branch_a, 1u);
    EXPECT_EQ(deep.contacts[0].branch_b, 2u);
    // Deeper in, deeper estimate; neither beyond the overlap the push made (+ a polygon's slack).
    EXPECT_GT(deep.contacts[0].depth, shallow.contacts[0].depth);
    EXPECT_LE(shallow.contacts[0].depth, 0.02f + 0.005f);
    EXPECT_LE(deep.contacts[0].depth, 0.05f + 0.005f);
    // Limb 2 came down from +z: the normal that moves limb 1 out of it points to −z.
    EXPECT_LT(deep.contacts[0].normal.z, -0.5f);
}

TreeModel dense_tree() {
    Result<TreeParameters> parameters = preset_parameters("birch");
    EXPECT_TRUE(parameters);
    GenerateOptions options;
    options.detail = 0.25f;
    options.leaves = false;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    EXPECT_TRUE(tree);
    return std::move(*tree);
}

WindClipSettings collision_clip(WindSettings wind) {
    WindClipSettings s;
    s.duration_seconds = 2.0;
    s.fps = 15.0;
    s.warmup_seconds = 1.0;
    s.wind = wind;
    s.normals = false;
    s.seed = 3;
    s.collisions.enabled = true;
    return s;
}

// The broad phase (capsules per stretch, edges traced only over their parts near another
// branch) must find exactly what tracing every edge whole finds: on storm frames of a dense tree,
// with and without leaves and pairs crossing at rest, on 2 threads against 1. It must also leave
// most edges untraced, or it is not a broad phase.
TEST(Collisions, TheBroadPhaseFindsExactlyWhatTracingEveryEdgeFinds) {
    Result<TreeParameters> parameters = preset_parameters("birch");
    ASSERT_TRUE(parameters);
    GenerateOptions generate;
    generate.detail = 0.25f;  // with leaves
    Result<TreeModel> tree = generate_tree(*parameters, generate);
    ASSERT_TRUE(tree);
    WindClipSettings clip = collision_clip(WindSettings::storm());
    clip.duration_seconds = 0.4;
    clip.collisions.enabled = false;
    Result<BakedClip> baked = bake_wind_clip(*tree, clip);
    ASSERT_TRUE(baked) << baked.error().message;
    const std::size_t floats = 3 * baked->vertex_count;
    // The storm's frames, and the rest pose with every vertex jittered by up to 4 mm and 15 mm
    // (no deformation could make: the capsules must hold whatever the positions are).
    std::vector<std::vector<float>> frames;
    for (std::uint64_t f = 0; f < baked->frame_count; ++f)
        frames.emplace_back(
            baked->positions.begin() + static_cast<std::ptrdiff_t>(f * floats),
            baked->positions.begin() + static_cast<std::ptrdiff_t>((f + 1) * floats));
    std::mt19937 random(7);
    for (const float jitter : {0.004f, 0.015f}) {
        std::uniform_real_distribution<float> offset(-jitter, jitter);
        std::vector<float> shaken = flat_positions(tree->mesh);
        for (float& x : shaken)
            x += offset(random);
        frames.push_back(std::move(shaken));
    }
    for (const bool leaves : {false, true})
        for (const bool ignore_rest : {false, true}) {
            CollisionOptions broad, whole;
            broad.include_leaves = whole.include_leaves = leaves;
            broad.ignore_rest_pairs = whole.ignore_rest_pairs = ignore_rest;
            broad.threads = 2;
            whole.threads = 1;
            whole.broad_phase = false;
            Result<CollisionDetector> a = CollisionDetector::create(*tree, broad);
            Result<CollisionDetector> b = CollisionDetector::create(*tree, whole);
            ASSERT_TRUE(a && b);
            ASSERT_GT(a->stretch_count(), 0u);
            EXPECT_EQ(b->stretch_count(), 0u);
            ASSERT_EQ(a->rest_contacts().size(), b->rest_contacts().size());
            std::uint64_t contacts = 0;
            FrameCollisions x, y;
            for (std::size_t f = 0; f < frames.size(); ++f) {
                const std::span<const float> positions(frames[f]);
                ASSERT_TRUE(a->check(positions, x));
                ASSERT_TRUE(b->check(positions, y));
                const std::string where = "frame " + std::to_string(f) +
                                          (leaves ? ", leaves" : "") +
                                          (ignore_rest ? ", rest pairs left out" : "");
                EXPECT_EQ(x.rays, y.rays) << where;
                EXPECT_EQ(y.traced, y.rays) << where;
                EXPECT_LT(2 * x.traced, x.rays) << where;
                EXPECT_EQ(x.crossings, y.crossings) << where;
                EXPECT_EQ(x.truncated, y.truncated) << where;
                ASSERT_EQ(x.contacts.size(), y.contacts.size()) << where;
                contacts += x.contacts.size();
                for (std::size_t i = 0; i < x.contacts.size(); ++i)
                    expect_same_contact(x.contacts[i], y.contacts[i], where);
            }
            // The storm does make contacts to compare (the rest pairs alone, when kept).
            EXPECT_GT(contacts, 0u)
                << (leaves ? "leaves" : "bark") << (ignore_rest ? ", ignore" : "");
        }
}

// A short storm on `tree` (0.4 s), baked without the collision check.
Result<BakedClip> short_storm(const TreeModel& tree) {
    WindClipSettings clip = collision_clip(WindSettings::storm());
    clip.duration_seconds = 0.4;
    clip.collisions.enabled = false;
    return bake_wind_clip(tree, clip);
}

// Frame f of a baked clip: #V×3 floats.
std::span<const float> clip_frame(const BakedClip& clip, std::size_t f) {
    const std::size_t floats = 3 * clip.vertex_count;
    return std::span<const float>(clip.positions.data() + f * floats, floats);
}

// The same frame result, bit for bit, from the same rays.
void expect_same_frame(const FrameCollisions& x, const FrameCollisions& y,
                       const std::string& where) {
    EXPECT_EQ(x.traced, y.traced) << where;  // the broad phase did the same work
    EXPECT_EQ(x.crossings, y.crossings) << where;
    ASSERT_EQ(x.contacts.size(), y.contacts.size()) << where;
    for (std::size_t i = 0; i < x.contacts.size(); ++i)
        expect_same_contact(x.contacts[i], y.contacts[i], where);
}

// The detector keeps its broad phase's buffers from frame to frame, but no result: a frame
// gives the same contacts, bit for bit, and the broad phase the same rays, whatever was checked
// before it — in order, backwards, scrubbed back and forth (as the viewer does), after the rest
// pose or after a frame with an error — as a fresh detector gives it.
TEST(Collisions, AFrameGivesTheSameResultWhateverWasCheckedBeforeIt) {
    const TreeModel tree = dense_tree();
    Result<BakedClip> baked = short_storm(tree);
    ASSERT_TRUE(baked) << baked.error().message;
    const auto frame = [&](std::size_t f) { return clip_frame(*baked, f); };
    ASSERT_GE(baked->frame_count, 5u);
    CollisionOptions options;
    options.threads = 2;
    // Each frame alone, on a fresh detector.
    std::vector<FrameCollisions> alone(baked->frame_count);
    std::uint64_t contacts = 0;
    for (std::size_t f = 0; f < baked->frame_count; ++f) {
        Result<CollisionDetector> fresh = CollisionDetector::create(tree, options);
        ASSERT_TRUE(fresh);
        ASSERT_TRUE(fresh->check(frame(f), alone[f]));
        contacts += alone[f].contacts.size();
    }
    ASSERT_GT(contacts, 0u);
    Result<CollisionDetector> detector = CollisionDetector::create(tree, options);
    ASSERT_TRUE(detector);
    const std::vector<float> rest = flat_positions(tree.mesh);
    std::vector<float> broken = rest;
    broken[7] = std::numeric_limits<float>::quiet_NaN();
    FrameCollisions x, scratch;
    const std::size_t last = baked->frame_count - 1;
    // In order, backwards, scrubbing, with the rest pose and a bad frame in between.
    std::vector<std::size_t> order;
    for (std::size_t f = 0; f <= last; ++f)
        order.push_back(f);
    for (std::size_t f = last + 1; f-- > 0;)
        order.push_back(f);
    for (const std::size_t f : {last, std::size_t{0}, last / 2, last, std::size_t{1}, last - 1})
        order.push_back(f);
    for (std::size_t step = 0; step < order.size(); ++step) {
        const std::size_t f = order[step];
        if (step % 5 == 4) {
            ASSERT_TRUE(detector->check(rest, scratch));
        }
        if (step % 7 == 6) {
            EXPECT_FALSE(detector->check(broken, scratch));
        }
        ASSERT_TRUE(detector->check(frame(f), x));
        expect_same_frame(x, alone[f],
                          "step " + std::to_string(step) + ", frame " + std::to_string(f));
    }
}

// check() refits Embree's scene on one of its threads while the others run the broad phase, and
// the rays wait for the refit: whatever the team (more threads than cores included, so that any
// thread may be descheduled at any stage), every frame gives what one thread gives, bit for bit,
// with the same rays. The frames come in jumps (last, first, ...), so that a ray traced before the
// refit (on the previous frame's scene) would find other crossings.
TEST(Collisions, TheRaysWaitForTheRefitWhateverTheTeam) {
    const TreeModel tree = dense_tree();
    Result<BakedClip> baked = short_storm(tree);
    ASSERT_TRUE(baked) << baked.error().message;
    std::vector<std::size_t> order;
    for (std::size_t f = 0; f < baked->frame_count; ++f)
        order.push_back(f % 2 == 0 ? f / 2 : baked->frame_count - 1 - f / 2);
    CollisionOptions options;
    options.threads = 1;
    Result<CollisionDetector> one = CollisionDetector::create(tree, options);
    ASSERT_TRUE(one);
    std::vector<FrameCollisions> expected(baked->frame_count);
    std::uint64_t contacts = 0;
    for (const std::size_t f : order) {
        ASSERT_TRUE(one->check(clip_frame(*baked, f), expected[f]));
        contacts += expected[f].contacts.size();
    }
    ASSERT_GT(contacts, 0u);
    for (const int threads : {2, 3, 5}) {
        options.threads = threads;
        Result<CollisionDetector> team = CollisionDetector::create(tree, options);
        ASSERT_TRUE(team);
        FrameCollisions x;
        for (int pass = 0; pass < 2; ++pass)
            for (const std::size_t f : order) {
                ASSERT_TRUE(team->check(clip_frame(*baked, f), x));
                expect_same_frame(x, expected[f],
                                  std::to_string(threads) + " threads, frame " + std::to_string(f));
            }
    }
}

// Each thread gathers its rays' crossings and copies them into the frame's buffer a batch at a
// time: a frame with more crossings than max_crossings counts every one of them, keeps exactly
// max_crossings (a batch that straddles the end is cut, not dropped or written past it) and says
// it was truncated, whatever the team; a frame that fits keeps all of them.
TEST(Collisions, AFrameCountsEveryCrossingAndKeepsWhatFitsWhateverTheTeam) {
    const TreeModel tree = dense_tree();
    Result<BakedClip> baked = short_storm(tree);
    ASSERT_TRUE(baked) << baked.error().message;
    CollisionOptions options;
    options.threads = 1;
    Result<CollisionDetector> unlimited = CollisionDetector::create(tree, options);
    ASSERT_TRUE(unlimited);
    const std::size_t kept = 100;  // not a multiple of a batch
    for (const int threads : {1, 2, 3}) {
        options.threads = threads;
        options.max_crossings = kept;
        Result<CollisionDetector> limited = CollisionDetector::create(tree, options);
        ASSERT_TRUE(limited);
        for (std::size_t f = 0; f < baked->frame_count; ++f) {
            const std::string where =
                std::to_string(threads) + " threads, frame " + std::to_string(f);
            FrameCollisions all, some;
            ASSERT_TRUE(unlimited->check(clip_frame(*baked, f), all));
            ASSERT_TRUE(limited->check(clip_frame(*baked, f), some));
            ASSERT_GT(all.crossings, kept + 64) << where;
            EXPECT_FALSE(all.truncated) << where;
            EXPECT_EQ(some.crossings, all.crossings) << where;
            EXPECT_EQ(some.traced, all.traced) << where;
            EXPECT_TRUE(some.truncated) << where;
            // What is kept is some of the frame's crossings: each pair is one of the frame's, with
            // no more crossings than it has.
            std::uint64_t in_contacts = 0, all_in_contacts = 0;
            for (const BranchContact& c : some.contacts) {
                in_contacts += c.crossings;
                const auto same_pair = [&](const BranchContact& d) {
                    return d.branch_a == c.branch_a && d.branch_b == c.branch_b;
                };
                const auto found =
                    std::find_if(all.contacts.begin(), all.contacts.end(), same_pair);
                ASSERT_NE(found, all.contacts.end()) << where << ": pair " << c.branch_a << "-"
                                                     << c.branch_b << " is not the frame's";
                EXPECT_LE(c.crossings, found->crossings) << where;
            }
            for (const BranchContact& c : all.contacts)
                all_in_contacts += c.crossings;
            EXPECT_EQ(in_contacts, kept) << where;
            EXPECT_EQ(all_in_contacts, all.crossings) << where;
        }
    }
}

// check() runs on the caller and on helper threads started with the detector (asleep between
// checks): a detector moved, move-assigned or destroyed, checked or not, keeps giving one
// thread's result and lets its helpers go (a helper left waiting would hang the destructor).
TEST(Collisions, ADetectorWithHelperThreadsCanBeMovedAndDestroyed) {
    const TreeModel tree = dense_tree();
    Result<BakedClip> baked = short_storm(tree);
    ASSERT_TRUE(baked) << baked.error().message;
    CollisionOptions options;
    options.threads = 1;
    Result<CollisionDetector> one = CollisionDetector::create(tree, options);
    ASSERT_TRUE(one);
    FrameCollisions expected, x;
    ASSERT_TRUE(one->check(clip_frame(*baked, 1), expected));
    ASSERT_FALSE(expected.contacts.empty());
    options.threads = 4;
    for (int k = 0; k < 8; ++k) {  // created and destroyed, never checked
        Result<CollisionDetector> idle = CollisionDetector::create(tree, options);
        ASSERT_TRUE(idle);
    }
    Result<CollisionDetector> first = CollisionDetector::create(tree, options);
    ASSERT_TRUE(first);
    ASSERT_TRUE(first->check(clip_frame(*baked, 0), x));
    CollisionDetector moved(std::move(*first));
    ASSERT_TRUE(moved.check(clip_frame(*baked, 1), x));
    expect_same_frame(x, expected, "moved");
    Result<CollisionDetector> other = CollisionDetector::create(tree, options);
    ASSERT_TRUE(other);
    ASSERT_TRUE(other->check(clip_frame(*baked, 0), x));
    moved = std::move(*other);  // the first detector's helpers stop here
    ASSERT_TRUE(moved.check(clip_frame(*baked, 1), x));
    expect_same_frame(x, expected, "move-assigned");
    Result<std::uint64_t> again = moved.retrace_last_check(false);
    ASSERT_TRUE(again);
    EXPECT_EQ(*again, expected.crossings);
}

// A ray keeps at most 16 crossings: the first 16 along its edge (by distance, then triangle),
// whatever order the traversal meets them in, so that the broad phase's shorter rays keep the
// same ones. A limb of one long segment passes through ten upright tubes: each of its edges
// (from its base ring, its smaller vertex index, at +x) crosses 20 walls and keeps those of the
// eight tubes nearest its base.
TEST(Collisions, ARayWithMoreCrossingsThanItKeepsKeepsTheNearest) {
    TreeModel model;
    add_tube_branch(model, {0, 0, 0}, {0, 3, 0}, 0.2f, 0.2f, Branch::no_parent, 0.0f, 16, 7);
    add_tube_branch(model, {2.2f, 1, 0}, {0.25f, 1, 0}, 0.03f, 0.03f, 0, 1.0f / 3.0f, 8, 2);
    for (int k = 0; k < 10; ++k) {
        const float x = 0.5f + 0.16f * static_cast<float>(k);
        add_tube_branch(model, {x, 0.5f, 0}, {x, 1.5f, 0}, 0.06f, 0.06f, 0, 0.5f / 3.0f, 8, 3);
    }
    CollisionOptions broad, whole;
    broad.threads = 2;
    whole.threads = 1;
    whole.broad_phase = false;
    const FrameCollisions x = check_rest(model, broad), y = check_rest(model, whole);
    EXPECT_TRUE(x.truncated);
    EXPECT_TRUE(y.truncated);
    EXPECT_EQ(x.crossings, y.crossings);
    EXPECT_LT(x.traced, y.traced);
    ASSERT_EQ(x.contacts.size(), y.contacts.size());
    for (std::size_t i = 0; i < x.contacts.size(); ++i)
        expect_same_contact(x.contacts[i], y.contacts[i], "contact " + std::to_string(i));
    // The limb's 16 long edges enter and leave each of the eight tubes nearest its base (branches
    // 4 to 11); the two far tubes (2, 3, at the smallest x) are crossed only where their own
    // edges meet the limb.
    std::uint32_t crossings[12] = {};
    for (const BranchContact& c : x.contacts)
        if (c.branch_a == 1 && c.branch_b >= 2 && c.branch_b < 12)
            crossings[c.branch_b] = c.crossings;
    for (int tube = 2; tube < 12; ++tube) {
        if (tube >= 4)
            EXPECT_GE(crossings[tube], 32u) << "tube " << tube;
        else
            EXPECT_LT(crossings[tube], 32u) << "tube " << tube;
        EXPECT_GT(crossings[tube], 0u) << "tube " << tube;
    }
}

// retrace_last_check(), for the benchmark: the last check's rays traced again on its scene find
// the same crossings; bare, the same hits as trace_bare() over the same rays.
TEST(Collisions, TheLastChecksRaysTracedAgainFindTheSameCrossings) {
    const TreeModel tree = dense_tree();
    Result<BakedClip> baked = short_storm(tree);
    ASSERT_TRUE(baked) << baked.error().message;
    CollisionOptions options;
    options.threads = 2;
    Result<CollisionDetector> detector = CollisionDetector::create(tree, options);
    ASSERT_TRUE(detector);
    FrameCollisions x;
    std::uint64_t crossings = 0;
    for (std::size_t f = 0; f < baked->frame_count; ++f) {
        ASSERT_TRUE(detector->check(clip_frame(*baked, f), x));
        crossings += x.crossings;
        Result<std::uint64_t> again = detector->retrace_last_check(false);
        ASSERT_TRUE(again);
        EXPECT_EQ(*again, x.crossings) << "frame " << f;
        Result<std::uint64_t> bare = detector->retrace_last_check(true);
        Result<std::uint64_t> updated =
            detector->trace_bare(clip_frame(*baked, f), CollisionDetector::BareRays::last_check);
        ASSERT_TRUE(bare && updated);
        EXPECT_EQ(*bare, *updated) << "frame " << f;
        EXPECT_LE(*bare, x.traced) << "frame " << f;
    }
    EXPECT_GT(crossings, 0u);
}

TEST(Collisions, AStormOnBirchCollidesAndABreezeDoesNot) {
    const TreeModel tree = dense_tree();
    CollisionReport storm, breeze;
    Result<BakedClip> a = bake_wind_clip(tree, collision_clip(WindSettings::storm()), {}, &storm);
    ASSERT_TRUE(a) << a.error().message;
    Result<BakedClip> b = bake_wind_clip(tree, collision_clip(WindSettings::breeze()), {}, &breeze);
    ASSERT_TRUE(b) << b.error().message;
    EXPECT_EQ(storm.frame_count(), a->frame_count);
    std::printf("storm: %llu of %llu frames collide, %zu pairs; breeze: %llu\n",
                static_cast<unsigned long long>(storm.frames_with_collisions()),
                static_cast<unsigned long long>(storm.frame_count()), storm.worst_pairs().size(),
                static_cast<unsigned long long>(breeze.frames_with_collisions()));
    EXPECT_GE(storm.frames_with_collisions(), 5u);
    EXPECT_EQ(breeze.frames_with_collisions(), 0u);
}

// The measure is frames with collisions (goal: −90 %); on this coarse tree the projection
// leaves a few contacts in most frames (bench_collisions measures the 100k-triangle birch), so the
// test holds what it does achieve here: four fifths of the contacts gone (measured: 430 → 46),
// the motion otherwise kept (measured: 1.7 cm of 1.37 m).
TEST(Collisions, TheResponseRemovesMostContactsOfAStorm) {
    const TreeModel tree = dense_tree();
    WindClipSettings settings = collision_clip(WindSettings::storm());
    settings.duration_seconds = 1.0;
    CollisionReport without, with;
    Result<BakedClip> plain = bake_wind_clip(tree, settings, {}, &without);
    ASSERT_TRUE(plain) << plain.error().message;
    settings.collisions.response = true;
    Result<BakedClip> pushed = bake_wind_clip(tree, settings, {}, &with);
    ASSERT_TRUE(pushed) << pushed.error().message;
    // The motion otherwise the same: the mean vertex displacement between the two clips, against
    // the mean displacement from rest.
    double change = 0.0, motion = 0.0;
    const std::size_t floats = 3 * plain->vertex_count;
    for (std::uint64_t f = 0; f < plain->frame_count; ++f)
        for (std::size_t v = 0; v < plain->vertex_count; ++v) {
            const float* p = plain->positions.data() + f * floats + 3 * v;
            const float* q = pushed->positions.data() + f * floats + 3 * v;
            change += glm::length(glm::vec3(p[0] - q[0], p[1] - q[1], p[2] - q[2]));
            motion += glm::length(glm::vec3(p[0], p[1], p[2]) - tree.mesh.positions[v]);
        }
    const double samples = static_cast<double>(plain->frame_count * plain->vertex_count);
    std::printf(
        "storm: %llu of %llu frames collide without the response, %llu with; mean vertex "
        "change %.4f m of %.4f m motion\n",
        static_cast<unsigned long long>(without.frames_with_collisions()),
        static_cast<unsigned long long>(without.frame_count()),
        static_cast<unsigned long long>(with.frames_with_collisions()), change / samples,
        motion / samples);
    const auto contacts = [](const CollisionReport& r) {
        std::size_t n = 0;
        for (const CollisionReport::Frame& f : r.frames())
            n += f.contacts.size();
        return n;
    };
    std::printf("contacts over the clip: %zu without, %zu with; pairs %zu without, %zu with\n",
                contacts(without), contacts(with), without.worst_pairs().size(),
                with.worst_pairs().size());
    ASSERT_GE(without.frames_with_collisions(), 5u);
    // The goal on this coarse tree too (with 16 passes it was 15 → 5 frames).
    EXPECT_LE(10 * with.frames_with_collisions(), without.frames_with_collisions());
    EXPECT_LE(5 * contacts(with), contacts(without));
    EXPECT_LT(change, 0.05 * motion);
}

TEST(Collisions, TheResponseClearsNineTenthsOfTheStormFramesOnAHundredThousandTriangleBirch) {
    Result<TreeParameters> parameters = preset_parameters("birch");
    ASSERT_TRUE(parameters);
    GenerateOptions options;
    options.detail = 1.0f;  // 97k bark triangles
    options.leaves = false;
    Result<TreeModel> tree = generate_tree(*parameters, options);
    ASSERT_TRUE(tree);
    WindClipSettings settings = collision_clip(WindSettings::storm());
    settings.duration_seconds = 1.0;
    CollisionReport without, with;
    Result<BakedClip> plain = bake_wind_clip(*tree, settings, {}, &without);
    ASSERT_TRUE(plain) << plain.error().message;
    settings.collisions.response = true;
    Result<BakedClip> pushed = bake_wind_clip(*tree, settings, {}, &with);
    ASSERT_TRUE(pushed) << pushed.error().message;
    std::printf(
        "storm, %zu triangles: %llu of %llu frames collide without the response, %llu "
        "with\n",
        tree->mesh.triangle_count(),
        static_cast<unsigned long long>(without.frames_with_collisions()),
        static_cast<unsigned long long>(without.frame_count()),
        static_cast<unsigned long long>(with.frames_with_collisions()));
    ASSERT_GE(without.frames_with_collisions(), 10u);
    EXPECT_LE(10 * with.frames_with_collisions(), without.frames_with_collisions());
}

TEST(Collisions, AProjectionSeparatesTheContactByItsDepthAndStopsTheApproach) {
    const TreeModel model = trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1.5f, 0}, {2, 0.5f, 0});
    Result<CageRig> rig = build_cage_rig(model, CageRigOptions{2, 1, 0.05f});
    ASSERT_TRUE(rig);
    Result<Binding> binding = build_binding(model.mesh, *rig, BindOptions{});
    ASSERT_TRUE(binding);
    const std::size_t controls = binding->control_count();
    std::vector<float> stiffness(controls, 100.0f), inverse_mass(controls, 2.0f);
    for (std::size_t k = 0; k < 4; ++k)
        inverse_mass[k] = 0.0f;  // the trunk's clamped base
    Result<CollisionResponse> response = CollisionResponse::create(*binding, stiffness, 0.0f);
    ASSERT_TRUE(response);
    FrameCollisions frame;
    BranchContact c = limb_contact(model);
    const auto last = static_cast<std::uint32_t>(model.mesh.vertex_count());
    // The crossing points: midway along an edge of limb 1, inside a triangle of limb 2.
    c.on_a = {{20, 21, 20}, {0.5f, 0.5f, 0.0f}};
    c.on_b = {{last - 30, last - 29, last - 14}, {0.2f, 0.3f, 0.5f}};
    frame.contacts.push_back(c);
    // Point b approaches a along +z at 1 m/s: every control moves along z only.
    std::vector<float> state(3 * controls, 0.0f), velocity(3 * controls, 0.0f);
    std::vector<std::uint32_t> ids(binding->max_weights_per_vertex());
    std::vector<float> weights(binding->max_weights_per_vertex());
    const auto along_z = [&](const ContactPoint& point, const std::vector<float>& values) {
        double sum = 0.0;
        for (int corner = 0; corner < 3; ++corner) {
            const std::size_t n = binding->vertex_weights(point.vertices[corner], ids, weights);
            for (std::size_t j = 0; j < n; ++j)
                sum += double(point.weights[corner]) * double(weights[j]) * values[3 * ids[j] + 2];
        }
        return sum;
    };
    const auto gap = [&](const std::vector<float>& values) {
        return along_z(c.on_a, values) - along_z(c.on_b, values);
    };
    for (std::uint32_t vertex : c.on_b.vertices) {
        const std::size_t n = binding->vertex_weights(vertex, ids, weights);
        for (std::size_t j = 0; j < n; ++j)
            if (inverse_mass[ids[j]] > 0.0f) velocity[3 * ids[j] + 2] = 1.0f;
    }
    ASSERT_LT(gap(velocity), -0.1);
    const std::vector<float> approaching = velocity;
    Result<std::size_t> applied = response->project(frame, inverse_mass, 0.002f, state, velocity);
    ASSERT_TRUE(applied);
    EXPECT_EQ(*applied, 1u);
    // The deformation is linear in the controls: a − b moved by depth + margin along the normal.
    EXPECT_NEAR(gap(state), 0.012, 1e-5);
    EXPECT_NEAR(gap(velocity), 0.0, 1e-4);
    for (std::size_t k = 0; k < controls; ++k) {
        EXPECT_EQ(state[3 * k], 0.0f);
        EXPECT_EQ(state[3 * k + 1], 0.0f);
        if (inverse_mass[k] == 0.0f) {
            EXPECT_EQ(state[3 * k + 2], 0.0f) << "clamped vertex " << k;
        }
    }
    // A pair moving apart keeps its velocity; the positions still separate.
    std::vector<float> receding(3 * controls, 0.0f), again(3 * controls, 0.0f);
    for (std::size_t i = 0; i < receding.size(); ++i)
        receding[i] = -approaching[i];
    ASSERT_GT(gap(receding), 0.1);
    const std::vector<float> receding_before = receding;
    ASSERT_TRUE(response->project(frame, inverse_mass, 0.0f, again, receding));
    EXPECT_EQ(receding, receding_before);
    EXPECT_NEAR(gap(again), 0.01, 1e-5);
    // Bad input: sizes, a negative margin, a vertex out of range.
    std::vector<float> short_state(3);
    EXPECT_FALSE(response->project(frame, inverse_mass, 0.0f, short_state, velocity));
    EXPECT_FALSE(response->project(frame, inverse_mass, -1.0f, state, velocity));
    frame.contacts[0].on_b.vertices[2] = 1u << 30;
    EXPECT_FALSE(response->project(frame, inverse_mass, 0.0f, state, velocity));
    frame.contacts[0].on_b = c.on_b;
    frame.contacts[0].vertex_a = 1u << 30;
    EXPECT_FALSE(response->project(frame, inverse_mass, 0.0f, state, velocity));
}

// Two limbs from different heights of the trunk; limb 2 slopes down onto limb 1 and sinks 3 cm
// into it at the tips; calm air. Returns limb 2's tip height minus limb 1's after `frames`
// frames at 30 fps.
float separation_after(int frames, bool respond) {
    TreeModel model;
    add_tube_branch(model, {0, 0, 0}, {0, 3, 0}, 0.2f, 0.2f, Branch::no_parent, 0.0f, 16, 7);
    add_tube_branch(model, {0, 1, 0}, {2, 1, 0}, 0.05f, 0.05f, 0, 1.0f / 3.0f, 16, 9);
    add_tube_branch(model, {0, 1.5f, 0.0f}, {2, 1.07f, 0.0f}, 0.05f, 0.05f, 0, 0.5f, 16, 9);
    TimelineSettings settings;
    settings.wind = WindSettings::calm();
    settings.rig = CageRigOptions{2, 1, 0.05f};
    settings.threads = 1;
    Result<Timeline> timeline = Timeline::create(model, settings);
    EXPECT_TRUE(timeline);
    Result<CollisionDetector> detector = CollisionDetector::create(model);
    EXPECT_TRUE(detector);
    Result<CollisionResponse> response = CollisionResponse::create(
        timeline->binding(), timeline->spring_model().vertex_stiffness(), 3.0f, 0.5f);
    EXPECT_TRUE(response);
    std::vector<float> force(timeline->controls().size());
    FrameCollisions frame;
    for (int f = 0; f < frames; ++f) {
        EXPECT_TRUE(timeline->advance_to(f / 30.0));
        EXPECT_TRUE(detector->check(timeline->positions(), frame));
        if (f == 0) {
            EXPECT_EQ(frame.contacts.size(), 1u);
        }
        if (!respond) continue;
        EXPECT_TRUE(response->forces(frame, 1.0 / 30.0, force));
        EXPECT_TRUE(timeline->set_external_force(force));
    }
    // The tip ring of each limb (ring 8 of 9).
    auto height = [&](std::uint32_t first) {
        float sum = 0.0f;
        for (std::uint32_t k = 0; k < 16; ++k)
            sum += timeline->positions()[3 * (first + 8 * 16 + k) + 1];
        return sum / 16.0f;
    };
    const std::uint32_t limb1 = 7 * 16 + 2, limb2 = limb1 + 9 * 16 + 2;
    return height(limb2) - height(limb1);
}

TEST(Collisions, TheResponsePushesCrossingBranchesApart) {
    const float before = separation_after(1, false);
    const float still = separation_after(6, false);
    const float pushed = separation_after(6, true);
    // Calm air: without the response nothing moves; with it the limbs move apart.
    EXPECT_NEAR(still, before, 1e-4f);
    EXPECT_GT(pushed, before + 0.005f) << "before " << before << ", pushed " << pushed;
}

TEST(Collisions, TheReportParsesBack) {
    const TreeModel model = trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1.5f, 0}, {2, 0.5f, 0});
    const FrameCollisions crossing = check_rest(model);
    ASSERT_EQ(crossing.contacts.size(), 1u);
    CollisionReport report(model.branches.size(), false, false);
    ASSERT_TRUE(report.add_frame(0, 0.0, FrameCollisions{}));
    ASSERT_TRUE(report.add_frame(1, 0.5, crossing));
    ASSERT_TRUE(report.add_frame(2, 1.0, FrameCollisions{}));
    FrameCollisions deeper = crossing;
    deeper.contacts[0].depth *= 2.0f;
    ASSERT_TRUE(report.add_frame(3, 1.5, deeper));
    EXPECT_FALSE(report.add_frame(3, 2.0, crossing));  // out of order

    test::ScratchDir dir("collisions_report");
    const std::string path = dir.file("report.json");
    ASSERT_TRUE(write_collision_report(report, path));
    std::ifstream in(path);
    const nlohmann::json json = nlohmann::json::parse(in);
    EXPECT_EQ(json["format"], "treecage-collisions");
    EXPECT_EQ(json["version"], 1);
    EXPECT_EQ(json["branch_count"], 3);
    EXPECT_EQ(json["frame_count"], 4);
    EXPECT_EQ(json["frames_with_collisions"], 2);
    ASSERT_EQ(json["pairs"].size(), 1u);
    const nlohmann::json& pair = json["pairs"][0];
    EXPECT_EQ(pair["branch_a"], 1);
    EXPECT_EQ(pair["branch_b"], 2);
    EXPECT_EQ(pair["first_frame"], 1);
    EXPECT_DOUBLE_EQ(pair["first_time"].get<double>(), 0.5);
    EXPECT_EQ(pair["frames"], 2);
    EXPECT_EQ(pair["max_depth_frame"], 3);
    EXPECT_FLOAT_EQ(pair["max_depth"].get<float>(), deeper.contacts[0].depth);
    ASSERT_EQ(json["frames"].size(), 2u);
    EXPECT_EQ(json["frames"][1]["frame"], 3);
    const nlohmann::json& contact = json["frames"][0]["contacts"][0];
    EXPECT_FLOAT_EQ(contact["point"][0].get<float>(), crossing.contacts[0].point.x);
    EXPECT_FLOAT_EQ(contact["depth"].get<float>(), crossing.contacts[0].depth);
    EXPECT_EQ(contact["crossings"], crossing.contacts[0].crossings);

    // A missing folder: an error naming the path, no file.
    const std::string missing = dir.file("no/such/folder/report.json");
    const Status bad = write_collision_report(report, missing);
    ASSERT_FALSE(bad);
    EXPECT_NE(bad.error().message.find("no/such/folder"), std::string::npos);
}

TEST(Collisions, BadInputIsAnErrorOrAnEmptyReport) {
    // A clip with no frames: an empty report that still writes and parses.
    const CollisionReport empty(1, false, false);
    EXPECT_EQ(empty.frame_count(), 0u);
    EXPECT_TRUE(empty.worst_pairs().empty());
    const nlohmann::json json = nlohmann::json::parse(collision_report_json(empty));
    EXPECT_EQ(json["frame_count"], 0);
    EXPECT_TRUE(json["pairs"].empty());

    // A tree with one branch: nothing to collide with.
    TreeModel single;
    add_tube_branch(single, {0, 0, 0}, {0, 2, 0}, 0.1f, 0.05f, Branch::no_parent, 0.0f);
    EXPECT_TRUE(check_rest(single).contacts.empty());

    const TreeModel model = trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1.5f, 0}, {2, 0.5f, 0});
    Result<CollisionDetector> detector = CollisionDetector::create(model);
    ASSERT_TRUE(detector);
    FrameCollisions frame;
    std::vector<float> positions = flat_positions(model.mesh);
    positions[3 * 17 + 1] = std::numeric_limits<float>::quiet_NaN();
    const Status nan = detector->check(positions, frame);
    ASSERT_FALSE(nan);
    EXPECT_NE(nan.error().message.find("vertex 17"), std::string::npos) << nan.error().message;
    EXPECT_TRUE(frame.contacts.empty());
    positions.pop_back();
    EXPECT_FALSE(detector->check(positions, frame));
    // The detector still works after refusing bad frames.
    ASSERT_TRUE(detector->check(flat_positions(model.mesh), frame));
    EXPECT_EQ(frame.contacts.size(), 1u);

    CollisionOptions bad;
    bad.junction_scale = std::numeric_limits<float>::quiet_NaN();
    EXPECT_FALSE(CollisionDetector::create(model, bad));
    TreeModel broken = model;
    broken.mesh.indices.push_back(9999);
    EXPECT_FALSE(CollisionDetector::create(broken));

    // A bake with a bad collision setting names it.
    WindClipSettings clip;
    clip.duration_seconds = 0.1;
    clip.threads = 1;
    clip.collisions.enabled = true;
    clip.collisions.response = true;
    clip.collisions.lookahead_frames = -1.0f;
    Result<BakedClip> baked = bake_wind_clip(model, clip);
    ASSERT_FALSE(baked);
    EXPECT_NE(baked.error().message.find("lookahead_frames"), std::string::npos);
    clip.collisions.lookahead_frames = 2.0f;
    clip.collisions.strength = std::numeric_limits<float>::infinity();
    EXPECT_FALSE(bake_wind_clip(model, clip));
    clip.collisions.strength = 4.0f;
    clip.collisions.iterations = CollisionSettings::max_iterations + 1;
    baked = bake_wind_clip(model, clip);
    ASSERT_FALSE(baked);
    EXPECT_NE(baked.error().message.find("iterations"), std::string::npos);
    clip.collisions.iterations = 16;
    clip.collisions.separation_margin = std::numeric_limits<float>::quiet_NaN();
    baked = bake_wind_clip(model, clip);
    ASSERT_FALSE(baked);
    EXPECT_NE(baked.error().message.find("separation_margin"), std::string::npos);

    // More crossings than kept: counted, flagged, never past the buffer.
    CollisionOptions tiny;
    tiny.max_crossings = 2;
    Result<CollisionDetector> small = CollisionDetector::create(model, tiny);
    ASSERT_TRUE(small);
    ASSERT_TRUE(small->check(flat_positions(model.mesh), frame));
    EXPECT_TRUE(frame.truncated);
    EXPECT_GT(frame.crossings, 2u);
    ASSERT_EQ(frame.contacts.size(), 1u);
    EXPECT_EQ(frame.contacts[0].crossings, 2u);
}

TEST(Collisions, ContactsBecomeForcesOnTheControlsThatMoveTheVertices) {
    const TreeModel model = trunk_with_two_limbs({0, 1, 0}, {2, 1, 0}, {0, 1.5f, 0}, {2, 0.5f, 0});
    Result<CageRig> rig = build_cage_rig(model, CageRigOptions{2, 1, 0.05f});
    ASSERT_TRUE(rig);
    Result<Binding> binding = build_binding(model.mesh, *rig, BindOptions{});
    ASSERT_TRUE(binding);
    const std::size_t controls = binding->control_count();
    std::vector<float> stiffness(controls, 100.0f);
    Result<CollisionResponse> response = CollisionResponse::create(*binding, stiffness, 2.0f, 0.5f);
    ASSERT_TRUE(response);
    FrameCollisions frame;
    const BranchContact c = limb_contact(model);
    frame.contacts.push_back(c);
    std::vector<float> force(3 * controls);
    ASSERT_TRUE(response->forces(frame, 0.1, force));
    // Each control that moves vertex a gets w_k · stiffness · strength · depth along the normal
    // (vertex b's controls are other cages' but the trunk's, shared, get both pushes).
    std::vector<std::uint32_t> ids(binding->max_weights_per_vertex());
    std::vector<float> weights(binding->max_weights_per_vertex());
    std::vector<std::uint32_t> ids_b(binding->max_weights_per_vertex());
    std::vector<float> weights_b(binding->max_weights_per_vertex());
    const std::size_t n = binding->vertex_weights(c.vertex_a, ids, weights);
    const std::size_t nb = binding->vertex_weights(c.vertex_b, ids_b, weights_b);
    std::vector<double> expected(controls, 0.0);
    for (std::size_t j = 0; j < n; ++j)
        expected[ids[j]] += 100.0 * weights[j] * 2.0 * 0.01;
    for (std::size_t j = 0; j < nb; ++j)
        expected[ids_b[j]] -= 100.0 * weights_b[j] * 2.0 * 0.01;
    for (std::size_t k = 0; k < controls; ++k) {
        EXPECT_NEAR(force[3 * k + 2], expected[k], 1e-5);
        EXPECT_EQ(force[3 * k], 0.0f);
    }
    ASSERT_GT(n, 0u);
    // Without contacts the force fades with the hold time.
    const float before = force[3 * ids[0] + 2];
    ASSERT_TRUE(response->forces(FrameCollisions{}, 0.5, force));
    EXPECT_NEAR(force[3 * ids[0] + 2], before * std::exp(-1.0f), 1e-5f * std::abs(before) + 1e-9f);
    // Bad input.
    std::vector<float> short_force(3);
    EXPECT_FALSE(response->forces(frame, 0.1, short_force));
    frame.contacts[0].vertex_a = 1u << 30;
    EXPECT_FALSE(response->forces(frame, 0.1, force));
    EXPECT_FALSE(CollisionResponse::create(*binding, stiffness, -1.0f));
}

}  // namespace
}  // namespace treecage
