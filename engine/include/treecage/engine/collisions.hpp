#pragma once
// Collision diagnostics: after a frame's deformation, where do the surfaces of two different
// branches cross? An Embree scene over the deformed triangles (dynamic, refit per frame, each
// triangle tagged with its branch) is probed with one ray along every mesh edge (origin at one
// end, tfar the edge's length); a crossing is an edge of one branch passing through the surface
// of another. A broad phase (capsules round stretches of each branch, per frame) leaves out the
// edges, and the parts of edges, that no other branch's surface comes near; the result is the
// same as tracing them all. Contacts a tree has by design are not collisions: a branch meeting its
// parent at the junction, leaves touching their own twig (they carry the twig's branch id). Per
// frame the crossings are reduced to one contact per branch pair; a CollisionReport gathers a
// clip's frames and writes the JSON report (docs/collisions.md). Optionally the contacts are fed
// back into the spring simulation as repulsion forces on the cage vertices (CollisionResponse).

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/binding.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// How the acceleration structure follows the deformation each frame.
enum class SceneUpdate : std::uint8_t {
    refit = 0,    ///< RTC_BUILD_QUALITY_REFIT: same tree of boxes, new bounds (the default)
    rebuild = 1,  ///< a fresh build every frame (for the benchmark's comparison)
};

/// How to check a tree.
struct CollisionOptions {
    /// Leaf cards take part (their triangles are in the scene and their edges are traced).
    bool include_leaves = false;
    /// The junction zone of a child branch: crossings between a child and its parent within
    /// junction_scale · (r_child + r_parent) / max(sin θ, 0.25) of the child's first skeleton
    /// point (at rest; θ the angle between the two axes there) are the junction, not a
    /// collision. [1], in [0, 100]
    float junction_scale = 1.5f;
    /// Pairs that already cross in the rest pose are the model's, not the animation's: with
    /// this set, create() finds them (CollisionDetector::rest_contacts()) and check() leaves them
    /// out. Generated trees have a few (a drooping limb's twig through the trunk).
    bool ignore_rest_pairs = false;
    SceneUpdate update = SceneUpdate::refit;
    /// Broad phase: each frame, every stretch of a branch (a run of its triangles along its
    /// axis) is bounded by a capsule, and an edge is traced only over the part of it that lies
    /// inside the capsule of another branch's stretch it may collide with (not its own branch,
    /// not a pair crossing at rest, not inside a parent–child junction zone). The result is the
    /// same, bit for bit, as tracing every edge whole (false: do that, for comparison).
    bool broad_phase = true;
    /// Threads for the check and for Embree's builds; 0 = all available (OpenMP's count). The
    /// detector starts threads − 1 helper threads, asleep between checks; check() runs on the
    /// calling thread and on the helpers that wake in time, and calls Embree's refit from one of
    /// them while the others run the broad phase. OpenMP work just before a check (the deformer,
    /// the simulation) should wait passively (OMP_WAIT_POLICY=passive, as `treecage` sets):
    /// libgomp's spinning workers otherwise hold the cores the helpers wake on.
    int threads = 0;
    /// Crossings one frame may record (preallocated); more are counted but not kept, and the
    /// frame says so (FrameCollisions::truncated). ≥ 1.
    std::size_t max_crossings = std::size_t{1} << 16;
};

/// A point on the mesh's surface as a combination of up to three vertices (the weights sum to
/// 1; unused slots have weight 0): it moves with the deformation exactly as those vertices do.
struct ContactPoint {
    std::uint32_t vertices[3] = {0, 0, 0};
    float weights[3] = {1.0f, 0.0f, 0.0f};
};

/// Two branches whose surfaces cross in one frame.
struct BranchContact {
    std::uint32_t branch_a = 0;  ///< the smaller branch id
    std::uint32_t branch_b = 0;  ///< the larger
    glm::vec3 point{0.0f};       ///< mean of the crossing points [m]
    /// How deep the two cross [m]: over the pair's crossings, the largest distance by which the
    /// part of an edge inside the other branch reaches below the surface it crossed (measured
    /// along that surface's normal; half the inside stretch when the edge passes right through).
    float depth = 0.0f;
    /// Unit direction that moves a out of b (−normal moves b out of a); zero if undetermined.
    glm::vec3 normal{0.0f};
    std::uint32_t crossings = 0;  ///< edge–surface crossings found for the pair
    /// A mesh vertex of each branch at the deepest crossing: the inside end of the crossing
    /// edge, and the crossed triangle's vertex nearest the crossing point.
    std::uint32_t vertex_a = 0, vertex_b = 0;
    /// The deepest crossing point on each surface: on a's and on b's (an edge's two ends and
    /// the point's place along it, or a triangle's corners and its barycentric coordinates).
    /// The projection moves these apart (CollisionResponse::project).
    ContactPoint on_a, on_b;
};

/// One frame's result. Reuse one object across frames: its storage is kept.
struct FrameCollisions {
    std::vector<BranchContact> contacts;  ///< sorted by (branch_a, branch_b)
    std::uint64_t rays = 0;               ///< edges checked (every edge of the scene)
    std::uint64_t traced = 0;             ///< of them, traced (those the broad phase kept)
    std::uint64_t crossings = 0;          ///< crossings found (including any not kept)
    bool truncated = false;               ///< more crossings than CollisionOptions::max_crossings
};

/// The Embree scene of one tree and the edge rays that probe it. Move-only. One detector per
/// tree; check() is not thread-safe (it uses its own threads: CollisionOptions::threads).
class CollisionDetector {
public:
    /// Builds the device (with an error callback), the scene over the tree's rest mesh and the
    /// edge list. Errors: bad options, a mesh that fails its basic checks (sizes, indices,
    /// branch ids), a non-finite rest position, an Embree error (its message).
    static Result<CollisionDetector> create(const TreeModel& model,
                                            const CollisionOptions& options = {});

    CollisionDetector(CollisionDetector&&) noexcept;
    CollisionDetector& operator=(CollisionDetector&&) noexcept;
    ~CollisionDetector();

    /// Updates the scene to `positions` (#V×3 [m], the deformed mesh) and finds the crossing
    /// branch pairs into `out` (cleared first). Errors (out is left empty): a wrong size, a NaN
    /// or infinite position (naming the vertex), an Embree error. Allocates nothing once `out`
    /// has held as many contacts as this frame has. Deterministic: the result does not depend
    /// on the thread count.
    Status check(std::span<const float> positions, FrameCollisions& out);

    /// Which rays trace_bare() traces.
    enum class BareRays : std::uint8_t {
        all_edges = 0,   ///< every edge, whole (what check() traces without the broad phase)
        last_check = 1,  ///< the rays the last check() traced (its broad phase's edges and spans)
    };

    /// For the benchmark: updates the scene like check() and traces edge rays with a bare
    /// rtcIntersect1 (no filter, no bookkeeping: the closest hit of any triangle). With
    /// BareRays::last_check, `positions` should be the last check()'s, so that the rays are
    /// the same. Returns the rays that hit something. Errors as check().
    Result<std::uint64_t> trace_bare(std::span<const float> positions,
                                     BareRays rays = BareRays::all_edges);

    /// For the benchmark: the rays the last check() traced (its broad phase's edges and spans),
    /// traced again on the scene as it is (no update, no broad phase): as check() traces them
    /// (the filter that collects every crossing, each crossing's depth; the result is dropped),
    /// or with `bare` by a bare rtcIntersect1 as trace_bare(). Returns the crossings found, or
    /// the rays that hit something. Call it right after check(), before any other update.
    /// Errors: an Embree error.
    Result<std::uint64_t> retrace_last_check(bool bare);

    /// Scene update only (the part of check() before tracing), for the benchmark.
    Status update_scene(std::span<const float> positions);

    /// The pairs crossing in the rest pose (with ignore_rest_pairs; else empty), sorted.
    std::span<const BranchContact> rest_contacts() const;

    std::size_t triangle_count() const;  ///< triangles in the scene
    std::size_t ray_count() const;       ///< edges checked per frame
    std::size_t stretch_count() const;   ///< capsules of the broad phase (0 without it)
    std::size_t branch_count() const;
    const CollisionOptions& options() const;

private:
    struct Impl;
    explicit CollisionDetector(std::unique_ptr<Impl> impl);
    std::unique_ptr<Impl> impl_;
};

/// The collision check of a baked wind clip (WindClipSettings::collisions).
struct CollisionSettings {
    bool enabled = false;           ///< check every frame and fill the bake's CollisionReport
    bool include_leaves = false;    ///< CollisionOptions::include_leaves
    bool ignore_rest_pairs = true;  ///< CollisionOptions::ignore_rest_pairs
    /// Feed every frame's contacts back into the simulation as repulsion (CollisionResponse).
    bool response = false;
    float strength = 4.0f;      ///< CollisionResponse strength [1], ≥ 0
    float hold_seconds = 0.5f;  ///< CollisionResponse hold time [s], ≥ 0
    /// The response looks ahead: it also checks the mesh extrapolated this many frames along
    /// its last frame's motion, so it pushes before the surfaces meet. 0 = react to contacts
    /// only. [0, 10]
    float lookahead_frames = 2.0f;
    /// Contact projection: after a frame's check, each contact moves the cage vertices that
    /// carry its two vertices apart (CollisionResponse::project: the smallest change of the
    /// controls, weighted by inverse mass, that separates them along the contact normal by
    /// depth + separation_margin, and that stops their approach), the frame is deformed and
    /// checked again, up to this many times (a pass that leaves no contact ends it early).
    /// 0 = forces only. [0, max_iterations]
    int iterations = 64;
    static constexpr int max_iterations = 256;
    /// Extra distance a projection separates a pair by, beyond its measured depth [m], ≥ 0.
    float separation_margin = 0.01f;
};

/// One branch pair over a clip.
struct PairSummary {
    std::uint32_t branch_a = 0, branch_b = 0;
    std::uint64_t first_frame = 0;  ///< the first frame the pair meets
    double first_time = 0.0;        ///< its time [s]
    std::uint64_t frames = 0;       ///< frames in which they cross
    float max_depth = 0.0f;         ///< deepest crossing over the clip [m]
    std::uint64_t max_depth_frame = 0;
    glm::vec3 max_depth_point{0.0f};  ///< contact point of that frame [m]
};

/// A clip's collisions: every frame's contacts, and per pair its first frame and worst depth.
class CollisionReport {
public:
    /// A frame of the contacts of one frame.
    struct Frame {
        std::uint64_t index = 0;
        double time = 0.0;  ///< [s]
        bool truncated = false;
        std::vector<BranchContact> contacts;
    };

    CollisionReport() = default;
    /// `branch_count`, `include_leaves` and `response` are written into the report as they are.
    CollisionReport(std::size_t branch_count, bool include_leaves, bool response);

    /// The pairs left out because they cross at rest (CollisionDetector::rest_contacts()).
    void set_rest_contacts(std::span<const BranchContact> contacts) {
        rest_contacts_.assign(contacts.begin(), contacts.end());
    }
    const std::vector<BranchContact>& rest_contacts() const { return rest_contacts_; }

    /// Appends frame `index` at `time` [s]. Frames must come in increasing index order (a frame
    /// out of order or with a non-finite time is an error). Frames without contacts are counted,
    /// not stored.
    Status add_frame(std::uint64_t index, double time, const FrameCollisions& frame);

    std::uint64_t frame_count() const { return frame_count_; }
    /// Frames with at least one contact.
    std::uint64_t frames_with_collisions() const { return frames_.size(); }
    /// The stored frames (those with contacts), in order.
    const std::vector<Frame>& frames() const { return frames_; }
    /// Every pair that ever crossed, worst first: by max_depth, then frames, then ids.
    std::vector<PairSummary> worst_pairs() const;
    /// The pair's summary, or null if it never crossed (a and b in either order).
    const PairSummary* pair(std::uint32_t a, std::uint32_t b) const;

    std::size_t branch_count() const { return branch_count_; }
    bool include_leaves() const { return include_leaves_; }
    bool response() const { return response_; }

private:
    std::size_t branch_count_ = 0;
    bool include_leaves_ = false, response_ = false;
    std::uint64_t frame_count_ = 0;
    bool any_frame_ = false;
    std::uint64_t last_index_ = 0;
    std::vector<Frame> frames_;
    std::vector<PairSummary> pairs_;  // sorted by (branch_a, branch_b)
    std::vector<BranchContact> rest_contacts_;
};

/// Writes the report as JSON (docs/collisions.md) to `path`, whole or not at all (AtomicFile).
/// Errors name the path.
Status write_collision_report(const CollisionReport& report, const std::string& path);

/// The report as a JSON text (what write_collision_report() writes).
std::string collision_report_json(const CollisionReport& report);

/// Turns contacts into repulsion forces on the cage vertices, for the spring simulation's
/// SpringLoads::external_force. A contact pushes its vertex_a along its normal and vertex_b
/// against it; the push on a mesh vertex goes to the controls that move it in proportion to
/// their binding weights (the transpose of the deformation, so the work matches), scaled by each
/// control's own stiffness: a push of `strength` · depth on control k is stiffness_k · w_k ·
/// strength · depth [N]. A control's force persists after the contact ends and fades with
/// `hold_seconds` (a new push replaces it when stronger), so that a pair pushed apart is not let
/// straight back. Move-only; allocates only in create().
class CollisionResponse {
public:
    /// binding: the tree's; control_stiffness: per cage vertex (#K) [N/m]
    /// (SpringModel::vertex_stiffness()). Errors: sizes that disagree, strength or hold_seconds
    /// negative or not finite.
    static Result<CollisionResponse> create(const Binding& binding,
                                            std::span<const float> control_stiffness,
                                            float strength, float hold_seconds = 0.5f);

    /// Fades the held forces by the frame's `seconds` (≥ 0) and adds this frame's contacts;
    /// writes the sum to `force` (#K×3 [N]). Errors: a wrong size, a contact's vertex out of
    /// range. Allocates nothing.
    Status forces(const FrameCollisions& frame, double seconds, std::span<float> force);

    /// Contact projection (position-based, as in PBD): for each contact, the smallest change of
    /// the controls under the inverse-mass metric that moves the crossing point on a (on_a) away
    /// from the one on b (on_b) along the normal by depth + margin, with g_k = W_ak − W_bk the
    /// difference of the two points' binding weights (each point's weights are its vertices'
    /// combined; a control moving both alike does not separate them):
    /// Δc_k = m_k⁻¹ g_k (depth + margin) n / Σ_j m_j⁻¹ g_j², and the same for the velocities so
    /// that the pair no longer approaches along n (inelastic: a receding pair is left alone).
    /// controls, velocities: #K×3, updated in place; inverse_mass: #K (0 for clamped vertices).
    /// A contact whose vertices the controls cannot pull apart (Σ m⁻¹ g² ≈ 0) is skipped.
    /// Returns the contacts applied. Errors: wrong sizes, a contact's vertex out of range or a
    /// non-finite value, a negative margin. Allocates nothing.
    Result<std::size_t> project(const FrameCollisions& frame, std::span<const float> inverse_mass,
                                float margin, std::span<float> controls,
                                std::span<float> velocities);

    /// Back to no force.
    void reset();

private:
    CollisionResponse() = default;
    const Binding* binding_ = nullptr;
    std::vector<float> stiffness_;
    float strength_ = 0.0f, hold_seconds_ = 0.0f;
    std::vector<float> held_;   // #K×3
    std::vector<float> fresh_;  // #K×3, this frame's pushes
    std::vector<std::uint32_t> controls_;
    std::vector<float> weights_;
    std::vector<std::uint32_t> merged_controls_;  // project(): the points' weight difference
    std::vector<float> merged_weights_;
};

}  // namespace treecage
