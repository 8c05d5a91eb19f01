#include "treecage/engine/collisions.hpp"

#include <embree3/rtcore.h>
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <span>
#include <sstream>
#include <system_error>
#include <thread>

#include <glm/geometric.hpp>
#include <glm/vec3.hpp>
#include <glm/vector_relational.hpp>
#include <nlohmann/json.hpp>

#include "treecage/engine/atomic_file.hpp"
#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

template <class... Parts>
Error error(const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    return Error{out.str()};
}

// Crossings one ray keeps (a ray along one edge rarely crosses more than two surfaces).
constexpr std::uint32_t max_hits_per_ray = 16;
// The rays start and end this fraction of the edge inside its ends, so that the triangles that
// share the edge's end vertices (coplanar with it, or touching it only at the end) never count.
constexpr float edge_margin = 1e-4f;

// The ray along a mesh edge from p0 (unit direction, the edge's length), its ends trimmed by the
// margin so the edge's own triangles do not count, and no hit yet.
// Only the fraction `span` of the edge is traced (within the margins): what the broad phase
// kept.
RTCRayHit edge_ray(glm::vec3 p0, glm::vec3 dir, float length, glm::vec2 span) {
    RTCRayHit hit;
    hit.ray.org_x = p0.x;
    hit.ray.org_y = p0.y;
    hit.ray.org_z = p0.z;
    hit.ray.dir_x = dir.x;
    hit.ray.dir_y = dir.y;
    hit.ray.dir_z = dir.z;
    hit.ray.tnear = std::max(edge_margin, span.x) * length;
    hit.ray.tfar = std::min(1.0f - edge_margin, span.y) * length;
    hit.ray.time = 0.0f;
    hit.ray.mask = ~0u;
    hit.ray.id = 0;
    hit.ray.flags = 0;
    hit.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    hit.hit.primID = RTC_INVALID_GEOMETRY_ID;
    hit.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    return hit;
}

glm::vec3 load3(const float* p) {
    return {p[0], p[1], p[2]};
}

// One edge–surface crossing, as kept for the frame's reduction.
struct Crossing {
    std::uint32_t a = 0, b = 0;  // branch pair, a < b
    std::uint32_t edge = 0;
    std::uint32_t triangle = 0;
    float t = 0.0f;  // along the edge [m]
    glm::vec3 point{0.0f};
    glm::vec3 push_a{0.0f};  // unit: moves a out of b
    float depth = 0.0f;
    std::uint32_t vertex_a = 0, vertex_b = 0;
    ContactPoint on_a, on_b;  // the crossing point on each branch's surface
};

bool crossing_before(const Crossing& x, const Crossing& y) {
    if (x.a != y.a) return x.a < y.a;
    if (x.b != y.b) return x.b < y.b;
    if (x.edge != y.edge) return x.edge < y.edge;
    if (x.t != y.t) return x.t < y.t;
    return x.triangle < y.triangle;
}

struct Edge {
    std::uint32_t v0 = 0, v1 = 0, branch = 0;
};

// An edge at the frame's positions: its start, unit direction and length (0 when degenerate).
struct EdgeSegment {
    glm::vec3 p0{0.0f}, dir{0.0f};
    float length = 0.0f;
};

EdgeSegment edge_segment(const float* positions, const Edge& edge) {
    EdgeSegment s;
    s.p0 = load3(positions + 3 * std::size_t{edge.v0});
    const glm::vec3 d = load3(positions + 3 * std::size_t{edge.v1}) - s.p0;
    s.length = glm::length(d);
    if (s.length > 0.0f) s.dir = d / s.length;
    return s;
}

// What the filter needs to tell a collision from a contact by design.
struct SceneTags {
    std::vector<std::uint32_t> triangle_branch;  // per scene triangle
    std::vector<std::int32_t> parent;            // per branch
    std::vector<glm::vec3> junction_point;       // per branch: its first skeleton point (at rest)
    std::vector<float> junction_radius2;         // per branch: squared junction-zone radius
    std::vector<std::uint64_t> rest_pairs;       // (a << 32 | b), a < b, sorted: left out
    std::vector<float> max_radius;               // per branch, its largest skeleton radius

    bool rest_pair(std::uint32_t a, std::uint32_t b) const {
        if (rest_pairs.empty()) return false;
        const std::uint64_t key = std::uint64_t{std::min(a, b)} << 32 | std::max(a, b);
        return std::binary_search(rest_pairs.begin(), rest_pairs.end(), key);
    }

    // By design: a child and its parent meeting inside the child's junction zone (at rest).
    bool junction(std::uint32_t a, std::uint32_t b, glm::vec3 rest_point) const {
        std::uint32_t child;
        if (parent[a] == static_cast<std::int32_t>(b))
            child = a;
        else if (parent[b] == static_cast<std::int32_t>(a))
            child = b;
        else
            return false;
        const glm::vec3 d = rest_point - junction_point[child];
        return glm::dot(d, d) < junction_radius2[child];
    }
};

// The device's error callback writes here; every Embree call site checks it afterwards.
struct ErrorSink {
    std::mutex mutex;
    std::string message;  // the first error since the last take()

    Status take(const char* what) {
        std::lock_guard<std::mutex> lock(mutex);
        if (message.empty()) return ok_status();
        Error e = error("collisions: Embree error while ", what, ": ", message);
        message.clear();
        return e;
    }
};

void device_error_callback(void* user, RTCError code, const char* message) {
    auto* sink = static_cast<ErrorSink*>(user);
    std::lock_guard<std::mutex> lock(sink->mutex);
    if (sink->message.empty())
        sink->message = "code " + std::to_string(static_cast<int>(code)) + " (" +
                        (message ? message : "no message") + ")";
}

// --- Broad phase geometry --------------------------------------------------------------------

// The ends of the parts of a stretch's edges (outside some junction zone): vertex_count of its
// own vertices (indices into the stretch's vertices, outer_vertices from first_vertex) and
// point_count points inside edges (outer_points from first_point).
struct PointSet {
    std::uint32_t first_vertex = 0, vertex_count = 0;
    std::uint32_t first_point = 0, point_count = 0;
};

// A branch's triangles are cut into stretches along its axis; each frame a stretch is bounded by
// a capsule (docs/collisions.md). A capsule is convex, so it holds the stretch's triangles
// whatever the deformation, as long as it holds their vertices.
struct Stretch {
    std::uint32_t branch = 0;
    std::uint32_t first_vertex = 0, vertex_count = 0;  // every vertex of its triangles
    // Axis anchors, one vertex per rest position: the lower half along the axis, then the upper.
    std::uint32_t first_anchor = 0, lower_count = 0, anchor_count = 0;
    std::uint32_t first_edge = 0, edge_count = 0;  // the edges it owns (traces)
    bool homogeneous = true;                       // all its edges are of its branch
    bool inside_own_junction = false;              // inside_junction(*this, branch)
    // The parts of its edges outside its own branch's junction zone (at rest), bounded by
    // Capsule::outer_radius.
    PointSet outer;
    bool outer_whole = true;  // no edge enters the zone: the parts are the whole edges
    // The zones of its branch's children that its edges enter: child_zone_count entries of
    // child_zones from first_child_zone.
    std::uint32_t first_child_zone = 0, child_zone_count = 0;
};

// The parts of a parent stretch's edges outside the junction zone of one child branch (at
// rest). Against that child, only they can cross.
struct ChildZone {
    std::uint32_t child = 0;
    PointSet points;
    // The junction_span() of each of the stretch's edges in the child's zone (empty where an
    // edge keeps out of it): its edge_count entries of child_zone_spans from first_span.
    std::uint32_t first_span = 0;
};

// A capsule round the part a0–a1 of another capsule's axis: what holds a set of points.
struct PartBound {
    glm::vec3 a0{0.0f}, a1{0.0f};
    float radius = 0.0f;
};

// A point on an edge that moves with it: v0 + fraction · (v1 − v0).
struct EdgePoint {
    std::uint32_t v0 = 0, v1 = 0;
    float fraction = 0.0f;
};

// A ray a check traced: its edge and the fraction of it.
struct TracedRay {
    std::uint32_t edge = 0;
    glm::vec2 span{0.0f, 1.0f};
};

// A stretch as the grid holds it: what a cell's pair test reads, in order. `key` is the
// stretch's branch when all its edges are of that branch (two such entries with the same key
// never meet), else a value no branch has.
struct GridEntry {
    glm::vec3 box_lo{0.0f}, box_hi{0.0f};
    std::uint32_t stretch = 0, key = 0;
    std::int32_t cell_lo[3] = {0, 0, 0};  // the first cell of its box
    std::uint32_t padding = 0;
};

// A stretch's bound in one frame.
struct Capsule {
    glm::vec3 a0{0.0f}, a1{0.0f};  // axis
    float radius = 0.0f;
    // A capsule round the part of the axis (outer_a0–outer_a1) that holds the parts of the
    // stretch's edges outside its own branch's junction zone (the whole capsule when no edge
    // enters the zone): what a child's stretch can meet its parent with.
    float outer_radius = 0.0f;
    glm::vec3 outer_a0{0.0f}, outer_a1{0.0f};
    glm::vec3 box_lo{0.0f}, box_hi{0.0f};                         // its bounding box
    std::int32_t cell_lo[3] = {0, 0, 0}, cell_hi[3] = {0, 0, 0};  // grid cells of its box
};

// The interval of τ where A τ² + 2 B τ + C ≤ 0, or false. Degenerate cases (A = 0) give a
// half-line or the whole line.
bool quadratic_interval(double a, double b, double c, double& lo, double& hi) {
    constexpr double inf = std::numeric_limits<double>::infinity();
    if (a <= 0.0) {
        if (b == 0.0) {
            if (c > 0.0) return false;
            lo = -inf, hi = inf;
        } else if (b > 0.0) {
            lo = -inf, hi = -c / (2.0 * b);
        } else {
            lo = -c / (2.0 * b), hi = inf;
        }
        return true;
    }
    const double disc = b * b - a * c;
    if (disc < 0.0) return false;
    // The stable form: no cancellation between −b and the root.
    const double q = -(b + std::copysign(std::sqrt(disc), b));
    double r0 = q / a, r1 = q != 0.0 ? c / q : r0;
    if (r0 > r1) std::swap(r0, r1);
    lo = r0, hi = r1;
    return true;
}

struct Interval {
    double lo = std::numeric_limits<double>::infinity();
    double hi = -std::numeric_limits<double>::infinity();
    bool empty() const { return !(lo <= hi); }
    void hull(double l, double h) { lo = std::min(lo, l), hi = std::max(hi, h); }
};

glm::dvec3 dvec(glm::vec3 v) {
    return {v.x, v.y, v.z};
}

// The part of the segment p0 + τ·d, τ ∈ [0, 1], that lies within `radius` of the segment a0–a1
// (inside that capsule). The capsule is convex, so the part is one interval: the hull of the
// parts inside its two end spheres and inside its cylinder. In double.
Interval capsule_interval(glm::vec3 p0f, glm::vec3 df, const Capsule& capsule) {
    const glm::dvec3 p0 = dvec(p0f), d = dvec(df), a0 = dvec(capsule.a0);
    const glm::dvec3 axis = dvec(capsule.a1) - a0;
    const double r2 = double(capsule.radius) * double(capsule.radius);
    Interval part;
    double lo, hi;
    const double dd = glm::dot(d, d);
    for (const glm::dvec3 centre : {a0, a0 + axis}) {
        const glm::dvec3 g = p0 - centre;
        if (quadratic_interval(dd, glm::dot(g, d), glm::dot(g, g) - r2, lo, hi)) part.hull(lo, hi);
    }
    const double length2 = glm::dot(axis, axis);
    if (length2 > 0.0) {
        const double length = std::sqrt(length2);
        const glm::dvec3 u = axis / length;
        const glm::dvec3 g = p0 - a0;
        const double s0 = glm::dot(g, u), sd = glm::dot(d, u);
        const glm::dvec3 w0 = g - s0 * u, wd = d - sd * u;
        if (quadratic_interval(glm::dot(wd, wd), glm::dot(w0, wd), glm::dot(w0, w0) - r2, lo, hi)) {
            // Within the slab 0 ≤ s0 + τ·sd ≤ length.
            if (sd != 0.0) {
                double t0 = -s0 / sd, t1 = (length - s0) / sd;
                if (t0 > t1) std::swap(t0, t1);
                lo = std::max(lo, t0), hi = std::min(hi, t1);
            } else if (s0 < 0.0 || s0 > length) {
                lo = 1.0, hi = 0.0;
            }
            if (lo <= hi) part.hull(lo, hi);
        }
    }
    part.lo = std::max(part.lo, 0.0);
    part.hi = std::min(part.hi, 1.0);
    return part;
}

// Squared distance between the segments p0–p1 and q0–q1 (Ericson, Real-Time Collision
// Detection, 5.1.9), in double.
double segment_distance2(glm::vec3 p0f, glm::vec3 p1f, glm::vec3 q0f, glm::vec3 q1f) {
    const glm::dvec3 p0 = dvec(p0f), q0 = dvec(q0f);
    const glm::dvec3 d1 = dvec(p1f) - p0, d2 = dvec(q1f) - q0, r = p0 - q0;
    const double a = glm::dot(d1, d1), e = glm::dot(d2, d2), f = glm::dot(d2, r);
    double s = 0.0, t = 0.0;
    if (a <= 0.0 && e <= 0.0) return glm::dot(r, r);
    if (a <= 0.0) {
        t = std::clamp(f / e, 0.0, 1.0);
    } else {
        const double c = glm::dot(d1, r);
        if (e <= 0.0) {
            s = std::clamp(-c / a, 0.0, 1.0);
        } else {
            const double b = glm::dot(d1, d2), den = a * e - b * b;
            s = den > 0.0 ? std::clamp((b * f - c * e) / den, 0.0, 1.0) : 0.0;
            t = (b * s + f) / e;
            if (t < 0.0) {
                t = 0.0, s = std::clamp(-c / a, 0.0, 1.0);
            } else if (t > 1.0) {
                t = 1.0, s = std::clamp((b - c) / a, 0.0, 1.0);
            }
        }
    }
    const glm::dvec3 gap = (p0 + s * d1) - (q0 + t * d2);
    return glm::dot(gap, gap);
}

// Arc length along a skeleton polyline of the point nearest x (the first and last segments go
// on past the ends: negative before the base, beyond the length past the tip).
double arc_position(std::span<const SkeletonPoint> skeleton, glm::vec3 xf) {
    if (skeleton.size() < 2) return 0.0;
    const glm::dvec3 x = dvec(xf);
    double best2 = std::numeric_limits<double>::infinity(), best = 0.0, along = 0.0;
    const std::size_t last = skeleton.size() - 1;
    for (std::size_t k = 0; k < last; ++k) {
        const glm::dvec3 a = dvec(skeleton[k].position), ab = dvec(skeleton[k + 1].position) - a;
        const double l2 = glm::dot(ab, ab), l = std::sqrt(l2);
        double u = l2 > 0.0 ? glm::dot(x - a, ab) / l2 : 0.0;
        if (k > 0) u = std::max(u, 0.0);
        if (k + 1 < last) u = std::min(u, 1.0);
        const glm::dvec3 gap = x - (a + u * ab);
        if (glm::dot(gap, gap) < best2) best2 = glm::dot(gap, gap), best = along + u * l;
        along += l;
    }
    return best;
}

// A grid coordinate: the cell of x in a grid from `origin` with cells of 1/inverse, clamped to
// [0, last] (so that any finite position gives a valid cell; the boxes all lie in the grid).
std::int32_t cell_of(float x, float origin, float inverse, std::int32_t last) {
    const double c = std::floor((double(x) - double(origin)) * double(inverse));
    if (!(c > 0.0)) return 0;
    return c >= double(last) ? last : static_cast<std::int32_t>(c);
}

// Waits until `done()` (another thread's work) holds: a short spin, then yielding the core (on a
// shared machine the thread being waited for may need it).
template <class Done>
void spin_until(Done done) {
    for (int spins = 0; !done(); ++spins)
        if (spins >= 64) std::this_thread::yield();
}

// Waits until another thread sets `flag`.
void wait_for(const std::atomic<bool>& flag) {
    spin_until([&] { return flag.load(std::memory_order_acquire); });
}

// check()'s helper threads: threads − 1 of them, started with the detector and asleep (in a
// futex, whatever OMP_WAIT_POLICY says) between checks. Not an OpenMP region because its end is
// a barrier that every thread of the team must reach: on a shared machine a helper may get its
// core only a time slice (milliseconds) after the check started, and the caller, having done all
// the work itself meanwhile, would wait for it (with libgomp's default policy, spinning). Here a
// helper joins a job only while it is open; the caller closes the job when the work is done and
// waits only for the helpers inside it, which are finishing their last chunk.
class HelperThreads {
public:
    HelperThreads() = default;
    HelperThreads(const HelperThreads&) = delete;
    HelperThreads& operator=(const HelperThreads&) = delete;
    ~HelperThreads() {
        stop_.store(true, std::memory_order_relaxed);
        generation_.fetch_add(1, std::memory_order_release);
        generation_.notify_all();
        for (std::thread& t : threads_)
            t.join();
    }

    // Starts up to `helpers` threads (fewer if the system refuses one: the check then runs on
    // fewer). Call once.
    void start(int helpers) {
        for (int k = 1; k <= helpers; ++k) {
            try {
                threads_.emplace_back([this, k] { loop(k); });
            } catch (const std::system_error&) {
                break;
            }
        }
    }

    // Runs body(0) on the calling thread and body(k) on each helper k that wakes before body(0)
    // returns; returns when every body that started has returned. The bodies must share the
    // work so that body(0) alone completes it.
    template <class Body>
    void run(Body& body) {
        if (threads_.empty()) {
            body(0);
            return;
        }
        call_ = [](void* b, int k) { (*static_cast<Body*>(b))(k); };
        body_ = &body;
        // Open (the count of helpers inside is kept: a late helper of the last job may be
        // between its two updates), then wake the helpers.
        state_.fetch_and(~closed, std::memory_order_release);
        generation_.fetch_add(1, std::memory_order_release);
        generation_.notify_all();
        body(0);
        state_.fetch_or(closed, std::memory_order_acq_rel);
        spin_until([this] { return (state_.load(std::memory_order_acquire) & ~closed) == 0; });
    }

private:
    static constexpr std::uint32_t closed = 1u << 31;

    void loop(int k) {
        std::uint32_t seen = 0;
        for (;;) {
            generation_.wait(seen, std::memory_order_acquire);
            if (stop_.load(std::memory_order_relaxed)) return;
            // Joining synchronises with the opening, so call_ and body_ are the open job's.
            if ((state_.fetch_add(1, std::memory_order_acq_rel) & closed) == 0) call_(body_, k);
            state_.fetch_sub(1, std::memory_order_release);
            // The job it joined (or missed) is at least this one: a helper never runs a job twice,
            // and at worst misses one that started meanwhile (the caller does its work).
            seen = generation_.load(std::memory_order_acquire);
        }
    }

    std::vector<std::thread> threads_;
    void (*call_)(void*, int) = nullptr;
    void* body_ = nullptr;
    // The closed bit and the count of helpers inside the job; the generation counts the jobs.
    alignas(64) std::atomic<std::uint32_t> state_{closed};
    alignas(64) std::atomic<std::uint32_t> generation_{0};
    std::atomic<bool> stop_{false};
};

}  // namespace

struct CollisionDetector::Impl {
    CollisionOptions options;
    int threads = 1;
    std::size_t vertex_count = 0;
    RTCDevice device = nullptr;
    RTCScene scene = nullptr;
    RTCGeometry geometry = nullptr;
    ErrorSink errors;

    std::vector<float> vertices;         // #V×3 + 1 padding float, shared with Embree
    std::vector<std::uint32_t> indices;  // 3 per scene triangle (mesh vertex indices)
    SceneTags tags;
    std::vector<float> rest;  // #V×3, for the junction test
    std::vector<Edge> edges;

    std::vector<BranchContact> rest_contacts;
    std::vector<Crossing> crossings;  // max_crossings, filled per frame
    std::atomic<std::uint64_t> crossing_count{0};

    // Broad phase (empty without it).
    std::vector<Stretch> stretches;
    std::vector<std::uint32_t> stretch_vertices, stretch_edges;
    // Per stretch, its anchors as indices into its own vertices (stretch_vertices from
    // first_vertex): the lower ones first.
    std::vector<std::uint32_t> stretch_anchors;
    std::vector<std::uint32_t> outer_vertices;  // PointSet's vertices (within their stretch)
    std::vector<EdgePoint> outer_points;        // PointSet's points inside edges
    // Per stretch vertex (stretch_vertices' order), this frame's: its place along its stretch's
    // axis (0 to 1, clamped) and its squared distance from there (bound_stretch()).
    std::vector<float> vertex_t, vertex_d2;
    std::vector<ChildZone> child_zones;
    std::vector<glm::vec2> child_zone_spans;    // ChildZone::first_span's
    std::vector<std::uint32_t> stretch_branch;  // per stretch, its branch (what meet() reads)
    std::vector<Capsule> capsules;              // per stretch, this frame's
    std::vector<Edge> slot_edges;               // the edges in stretch order (stretch_edges' order)
    std::vector<glm::vec2> slot_junction;  // per slot: junction_span() in its own branch's zone
    // Per slot, the zones of its branch's children that its rest edge enters (zone_first has
    // #slots + 1 offsets into zones): the child and the edge's junction_span() in its zone.
    std::vector<std::uint32_t> zone_first;
    std::vector<std::pair<std::uint32_t, glm::vec2>> zones;
    std::vector<glm::vec2> spans;        // per slot: the fraction of it this frame traces
    float cell_size = 1.0f;              // the grid's, at rest (doubled in a frame that needs it)
    std::vector<std::uint32_t> buckets;  // cell capacity + 1 offsets into grid
    std::vector<GridEntry> grid;         // by cell
    std::int32_t grid_last[3] = {0, 0, 0};  // this frame's last cell on each axis
    std::uint32_t grid_nx = 1, grid_ny = 1;
    std::size_t grid_cells = 0;       // this frame's cells
    std::vector<std::uint32_t> fill;  // per cell, while filling
    // This frame's candidate pairs: per thread, the pairs (a << 32 | b) its cells found whose
    // capsules meet, a the stretch whose edges meet b's capsule (grown, never shrunk); then by
    // stretch (partner_first: #stretches + 1 offsets into partners) and the stretches that have
    // any (active).
    std::vector<std::vector<std::uint64_t>> thread_pairs;
    std::vector<std::uint32_t> partner_first, partners, active;
    float frame_scale = 0.0f;                  // largest |coordinate| of the frame [m]
    glm::vec3 frame_lo{0.0f}, frame_hi{0.0f};  // the frame's vertices' bounds [m]
    glm::vec3 grid_origin{0.0f};               // this frame's grid: its first cell's corner
    float grid_inverse = 1.0f;                 // 1 / its cell size

    ~Impl() {
        if (geometry) rtcReleaseGeometry(geometry);
        if (scene) rtcReleaseScene(scene);
        if (device) rtcReleaseDevice(device);
    }

    Status take_device_error(const char* what) { return errors.take(what); }
    Status scan_positions(std::span<const float> positions);
    Status commit_positions(std::span<const float> positions);

    void build_stretches(const TreeModel& model, std::span<const std::uint64_t> edge_keys);
    std::size_t bound_stretch(std::size_t i, const float* p, float pad);
    // The grid: its cells for this frame's bounds (plan_grid, before the capsules), a capsule's
    // cells (place: returns how many), then the entries (build_grid, given their count).
    void plan_grid();
    std::size_t place(Capsule& c) const;
    void build_grid(std::size_t entries);
    PartBound bound_points(const Capsule& c, const Stretch& s, const PointSet& set, const float* p,
                           float pad) const;
    bool may_meet(std::uint32_t a, std::uint32_t b, const float* p) const;
    glm::vec2 junction_span(std::uint32_t v0, std::uint32_t v1, std::size_t child) const;
    bool inside_junction(const Stretch& s, std::size_t child) const;
    void find_pairs(std::size_t first_cell, std::size_t end_cell, const float* p,
                    std::vector<std::uint64_t>& out);
    void collect_partners();
    void find_spans(std::uint32_t stretch, const float* p);
    // A block of one stretch's edges (from slot first_slot) at the frame's positions.
    struct EdgeBlock {
        static constexpr std::uint32_t capacity = 128;
        std::uint32_t first_slot = 0, count = 0;
        float p0[3][capacity], p1[3][capacity];  // the ends, by axis
    };
    void meet(const Stretch& s, std::uint32_t other, const EdgeBlock& block);
    // One thread's crossings and traced rays, gathered and then copied into the frame's shared
    // buffers a batch at a time: the two threads' rays otherwise take their slots one by one
    // from the same counters, their records sharing cache lines.
    struct alignas(64) RayOutput {
        static constexpr std::uint32_t crossing_capacity = 64, ray_capacity = 256;
        std::uint32_t crossing_count = 0, ray_count = 0;
        Crossing crossings[crossing_capacity];
        TracedRay rays[ray_capacity];
    };
    void flush(RayOutput& out);
    // Traces edge e over the fraction `span` of it into `out` (flushed when full; flush() it at
    // the end). `record`: list the ray in traced_rays (check() does; retrace_last_check() not).
    bool trace(std::size_t e, glm::vec2 span, const float* p, RayOutput& out, bool record = true);
    // The bare closest-hit rays of trace_bare() on the scene as it is: every edge, or the last
    // check's rays. Returns the rays that hit something.
    std::uint64_t trace_bare_rays(bool all);
    std::atomic<std::uint64_t> lost{0};  // crossings beyond max_hits_per_ray this frame
    std::vector<TracedRay> traced_rays;  // the rays the last check traced, any order
    std::atomic<std::uint64_t> traced_count{0};
    std::vector<RayOutput> ray_outputs;  // per thread (HelperThreads::run's `me`)
    HelperThreads helpers;               // last: stopped before the rest is destroyed

    // fn(first, end, me) over [0, count) in chunks of `chunk`, handed out from a counter to the
    // caller and the helpers (HelperThreads::run).
    template <class Fn>
    void for_chunks(std::size_t count, std::size_t chunk, Fn&& fn) {
        struct alignas(64) Counter {
            std::atomic<std::size_t> value{0};
        } next;
        auto body = [&](int me) {
            for (;;) {
                const std::size_t first = next.value.fetch_add(chunk, std::memory_order_relaxed);
                if (first >= count) break;
                fn(first, std::min(first + chunk, count), me);
            }
        };
        helpers.run(body);
    }
};

namespace {

// What one ray along one edge knows; its filter collects every crossing it passes.
struct RayContext {
    RTCIntersectContext base;  // first: Embree hands the filter a pointer to it
    const SceneTags* tags = nullptr;
    std::uint32_t branch = 0;
    glm::vec3 rest0{0.0f}, rest1{0.0f};
    float length = 1.0f;
    std::uint32_t count = 0;
    std::uint32_t overflow = 0;
    float t[max_hits_per_ray];
    std::uint32_t triangle[max_hits_per_ray];
    float u[max_hits_per_ray], v[max_hits_per_ray];  // the hit's barycentric coordinates
};

// Occlusion filter: records each hit on another branch's surface that is not a junction, and
// rejects every hit so the traversal goes on to the next one (all crossings, not the first). A
// ray keeps the max_hits_per_ray crossings first in (t, triangle) order, whatever order the
// traversal meets them in (so a shorter ray over the same crossings keeps the same ones).
void collect_crossings(const RTCFilterFunctionNArguments* args) {
    auto* ray = reinterpret_cast<RayContext*>(args->context);
    const SceneTags& tags = *ray->tags;
    for (unsigned i = 0; i < args->N; ++i) {
        if (args->valid[i] == 0) continue;
        args->valid[i] = 0;
        const std::uint32_t triangle = RTCHitN_primID(args->hit, args->N, i);
        const std::uint32_t other = tags.triangle_branch[triangle];
        if (other == ray->branch) continue;
        const float t = RTCRayN_tfar(args->ray, args->N, i);
        const glm::vec3 rest = ray->rest0 + (t / ray->length) * (ray->rest1 - ray->rest0);
        if (tags.junction(ray->branch, other, rest) || tags.rest_pair(ray->branch, other)) continue;
        std::uint32_t at = ray->count;
        if (at < max_hits_per_ray) {
            ++ray->count;
        } else {
            // Full (rare): the new crossing replaces the last one kept in (t, triangle) order
            // if it comes before it.
            ++ray->overflow;
            at = 0;
            for (std::uint32_t k = 1; k < max_hits_per_ray; ++k)
                if (ray->t[k] > ray->t[at] ||
                    (ray->t[k] == ray->t[at] && ray->triangle[k] > ray->triangle[at]))
                    at = k;
            if (t > ray->t[at] || (t == ray->t[at] && triangle > ray->triangle[at])) continue;
        }
        ray->t[at] = t;
        ray->triangle[at] = triangle;
        ray->u[at] = RTCHitN_u(args->hit, args->N, i);
        ray->v[at] = RTCHitN_v(args->hit, args->N, i);
    }
}

}  // namespace

CollisionDetector::CollisionDetector(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
CollisionDetector::CollisionDetector(CollisionDetector&&) noexcept = default;
CollisionDetector& CollisionDetector::operator=(CollisionDetector&&) noexcept = default;
CollisionDetector::~CollisionDetector() = default;

std::size_t CollisionDetector::triangle_count() const {
    return impl_->tags.triangle_branch.size();
}
std::size_t CollisionDetector::ray_count() const {
    return impl_->edges.size();
}
std::size_t CollisionDetector::stretch_count() const {
    return impl_->stretches.size();
}
std::size_t CollisionDetector::branch_count() const {
    return impl_->tags.parent.size();
}
std::span<const BranchContact> CollisionDetector::rest_contacts() const {
    return impl_->rest_contacts;
}
const CollisionOptions& CollisionDetector::options() const {
    return impl_->options;
}

Result<CollisionDetector> CollisionDetector::create(const TreeModel& model,
                                                    const CollisionOptions& options) {
    if (!std::isfinite(options.junction_scale) || options.junction_scale < 0.0f ||
        options.junction_scale > 100.0f)
        return error("collisions: junction_scale = ", options.junction_scale,
                     " is out of range [0, 100]");
    if (options.threads < 0)
        return error("collisions: threads = ", options.threads, " must be 0 (all) or positive");
    if (options.max_crossings < 1 || options.max_crossings > (std::size_t{1} << 28))
        return error("collisions: max_crossings = ", options.max_crossings,
                     " is out of range [1, 2^28]");
    if (options.update != SceneUpdate::refit && options.update != SceneUpdate::rebuild)
        return error("collisions: unknown scene update ", static_cast<int>(options.update));
    if (Status s = validate(model, "collisions"); !s) return s.error();
    const Mesh& mesh = model.mesh;
    if (mesh.vertex_count() >= (std::size_t{1} << 31))
        return error("collisions: ", mesh.vertex_count(), " vertices is more than 2^31");

    auto impl = std::make_unique<Impl>();
    Impl& d = *impl;
    d.options = options;
    d.threads = options.threads > 0 ? options.threads : omp_get_max_threads();
    d.ray_outputs.resize(static_cast<std::size_t>(d.threads));
    d.helpers.start(d.threads - 1);
    d.vertex_count = mesh.vertex_count();
    d.vertices.assign(3 * d.vertex_count + 1, 0.0f);
    d.rest.resize(3 * d.vertex_count);
    for (std::size_t v = 0; v < d.vertex_count; ++v)
        for (int c = 0; c < 3; ++c)
            d.rest[3 * v + c] = d.vertices[3 * v + c] = mesh.positions[v][c];

    // Branch relations and junction zones.
    const std::size_t branches = model.branches.size();
    d.tags.parent.resize(branches);
    d.tags.junction_point.assign(branches, glm::vec3(0.0f));
    d.tags.junction_radius2.assign(branches, 0.0f);
    d.tags.max_radius.assign(branches, 0.0f);
    for (std::size_t b = 0; b < branches; ++b) {
        const Branch& branch = model.branches[b];
        for (const SkeletonPoint& point : branch.skeleton)
            d.tags.max_radius[b] = std::max(d.tags.max_radius[b], point.radius);
        d.tags.parent[b] = branch.parent;
        if (branch.parent < 0) continue;
        const Branch& parent = model.branches[static_cast<std::size_t>(branch.parent)];
        const SkeletonPoint base = branch.skeleton.front();
        const glm::vec3 child_axis = branch.skeleton[1].position - base.position;
        const float t = branch.attach_parameter;
        const glm::vec3 parent_axis =
            skeleton_point_at(parent.skeleton, std::min(1.0f, t + 0.01f)).position -
            skeleton_point_at(parent.skeleton, std::max(0.0f, t - 0.01f)).position;
        const float lengths = glm::length(child_axis) * glm::length(parent_axis);
        const float sine =
            lengths > 0.0f ? glm::length(glm::cross(child_axis, parent_axis)) / lengths : 1.0f;
        const float parent_radius = skeleton_point_at(parent.skeleton, t).radius;
        const float radius =
            options.junction_scale * (base.radius + parent_radius) / std::max(sine, 0.25f);
        d.tags.junction_point[b] = base.position;
        d.tags.junction_radius2[b] = radius * radius;
    }

    // Scene triangles (leaf cards only if asked) and their unique edges.
    std::vector<std::uint64_t> edge_keys;
    for (std::size_t f = 0; f < mesh.triangle_count(); ++f) {
        const std::uint32_t* tri = mesh.indices.data() + 3 * f;
        if (!options.include_leaves && mesh.materials[tri[0]] == Material::leaf) continue;
        d.indices.insert(d.indices.end(), tri, tri + 3);
        d.tags.triangle_branch.push_back(mesh.branch_ids[tri[0]]);
        for (int k = 0; k < 3; ++k) {
            const std::uint32_t a = tri[k], b = tri[(k + 1) % 3];
            if (a == b) continue;
            edge_keys.push_back(std::uint64_t{std::min(a, b)} << 32 | std::max(a, b));
        }
    }
    std::sort(edge_keys.begin(), edge_keys.end());
    edge_keys.erase(std::unique(edge_keys.begin(), edge_keys.end()), edge_keys.end());
    d.edges.reserve(edge_keys.size());
    for (std::uint64_t key : edge_keys) {
        const auto v0 = static_cast<std::uint32_t>(key >> 32), v1 = static_cast<std::uint32_t>(key);
        d.edges.push_back({v0, v1, mesh.branch_ids[v0]});
    }
    d.crossings.resize(options.max_crossings);
    d.traced_rays.resize(d.edges.size());
    if (options.broad_phase && !d.edges.empty()) d.build_stretches(model, edge_keys);

    // The device, its error callback, and the dynamic scene.
    // check() calls the refit from one of its threads while the others run the broad phase;
    // Embree's own workers may join the refit (the same wall time as a one-thread device, which
    // would also limit every TBB user in the process: Embree 3's thread count is process-wide).
    const std::string config = options.threads > 0 ? "threads=" + std::to_string(d.threads) : "";
    d.device = rtcNewDevice(config.c_str());
    if (!d.device)
        return error("collisions: cannot create an Embree device (error ",
                     static_cast<int>(rtcGetDeviceError(nullptr)), ")");
    rtcSetDeviceErrorFunction(d.device, device_error_callback, &d.errors);
    d.scene = rtcNewScene(d.device);
    rtcSetSceneFlags(d.scene, RTC_SCENE_FLAG_DYNAMIC | RTC_SCENE_FLAG_COMPACT |
                                  RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION);
    rtcSetSceneBuildQuality(d.scene, RTC_BUILD_QUALITY_LOW);
    if (!d.tags.triangle_branch.empty()) {
        d.geometry = rtcNewGeometry(d.device, RTC_GEOMETRY_TYPE_TRIANGLE);
        rtcSetGeometryBuildQuality(d.geometry, options.update == SceneUpdate::refit
                                                   ? RTC_BUILD_QUALITY_REFIT
                                                   : RTC_BUILD_QUALITY_LOW);
        // Shared buffers: Embree reads 16 bytes per vertex, hence the padding float.
        rtcSetSharedGeometryBuffer(d.geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                   d.vertices.data(), 0, 3 * sizeof(float), d.vertex_count);
        rtcSetSharedGeometryBuffer(d.geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                   d.indices.data(), 0, 3 * sizeof(std::uint32_t),
                                   d.tags.triangle_branch.size());
        rtcCommitGeometry(d.geometry);
        rtcAttachGeometry(d.scene, d.geometry);
    }
    rtcCommitScene(d.scene);
    if (Status s = d.take_device_error("building the scene"); !s) return s.error();
    CollisionDetector detector(std::move(impl));
    if (options.ignore_rest_pairs) {
        FrameCollisions rest;
        Impl& r = *detector.impl_;
        if (Status s = detector.check(std::span<const float>(r.rest), rest); !s) return s.error();
        r.rest_contacts = rest.contacts;
        for (const BranchContact& c : rest.contacts)
            r.tags.rest_pairs.push_back(std::uint64_t{c.branch_a} << 32 | c.branch_b);
    }
    return detector;
}

// --- Broad phase -----------------------------------------------------------------------------

// Cuts each branch's triangles (bark and leaf cards apart) into stretches along its skeleton
// (rest pose): sorted by where their lowest vertex lies along it, a new stretch starting where a
// triangle starts more than half the run's median triangle extent past the stretch's first; on a
// generated tube, one ring-to-ring segment each. Gives each edge to the stretch of the first
// triangle that has it, and sizes the per-frame buffers.
void CollisionDetector::Impl::build_stretches(const TreeModel& model,
                                              std::span<const std::uint64_t> edge_keys) {
    const Mesh& mesh = model.mesh;
    const std::size_t triangle_count = tags.triangle_branch.size();
    const auto rest_at = [&](std::uint32_t v) { return load3(rest.data() + 3 * std::size_t{v}); };
    // Where along its branch's skeleton each triangle starts (its lowest vertex, at rest) and
    // how far along it reaches.
    std::vector<double> start(triangle_count), extent(triangle_count);
    for (std::size_t f = 0; f < triangle_count; ++f) {
        const std::vector<SkeletonPoint>& skeleton =
            model.branches[tags.triangle_branch[f]].skeleton;
        double lo = std::numeric_limits<double>::infinity(), hi = -lo;
        for (int k = 0; k < 3; ++k) {
            const double s = arc_position(skeleton, rest_at(indices[3 * f + k]));
            lo = std::min(lo, s), hi = std::max(hi, s);
        }
        start[f] = lo;
        extent[f] = hi - lo;
    }
    const auto material = [&](std::size_t f) { return mesh.materials[indices[3 * f]]; };
    std::vector<std::uint32_t> sorted(triangle_count);
    for (std::size_t f = 0; f < triangle_count; ++f)
        sorted[f] = static_cast<std::uint32_t>(f);
    std::sort(sorted.begin(), sorted.end(), [&](std::uint32_t x, std::uint32_t y) {
        if (tags.triangle_branch[x] != tags.triangle_branch[y])
            return tags.triangle_branch[x] < tags.triangle_branch[y];
        if (material(x) != material(y)) return material(x) < material(y);
        if (start[x] != start[y]) return start[x] < start[y];
        return x < y;
    });

    // Runs of one branch and material; each cut where a triangle starts more than half the
    // run's median triangle extent past the stretch's first one (a tube: one ring segment).
    std::vector<std::uint32_t> stretch_of(triangle_count);
    std::vector<double> extents;
    std::vector<std::uint32_t> members, anchors;
    std::vector<double> anchor_s;
    for (std::size_t i = 0; i < triangle_count;) {
        std::size_t end = i;
        while (end < triangle_count &&
               tags.triangle_branch[sorted[end]] == tags.triangle_branch[sorted[i]] &&
               material(sorted[end]) == material(sorted[i]))
            ++end;
        extents.clear();
        for (std::size_t j = i; j < end; ++j)
            extents.push_back(extent[sorted[j]]);
        std::nth_element(extents.begin(), extents.begin() + extents.size() / 2, extents.end());
        const double tolerance = 0.5 * extents[extents.size() / 2];
        const std::uint32_t branch = tags.triangle_branch[sorted[i]];
        const std::vector<SkeletonPoint>& skeleton = model.branches[branch].skeleton;
        for (std::size_t j = i; j < end;) {
            const double s0 = start[sorted[j]];
            const auto id = static_cast<std::uint32_t>(stretches.size());
            members.clear();
            std::size_t k = j;
            for (; k < end && start[sorted[k]] <= s0 + tolerance; ++k) {
                stretch_of[sorted[k]] = id;
                members.insert(members.end(), indices.data() + 3 * std::size_t{sorted[k]},
                               indices.data() + 3 * std::size_t{sorted[k]} + 3);
            }
            j = k;
            std::sort(members.begin(), members.end());
            members.erase(std::unique(members.begin(), members.end()), members.end());
            Stretch stretch;
            stretch.branch = branch;
            stretch.first_vertex = static_cast<std::uint32_t>(stretch_vertices.size());
            stretch.vertex_count = static_cast<std::uint32_t>(members.size());
            stretch_vertices.insert(stretch_vertices.end(), members.begin(), members.end());
            // Anchors: one vertex per rest position (a tube's seam repeats one), so that the
            // means are the rings' centres; split at the middle of their span along the axis.
            anchors = members;
            const auto position_less = [&](std::uint32_t x, std::uint32_t y) {
                const glm::vec3 a = rest_at(x), b = rest_at(y);
                if (a.x != b.x) return a.x < b.x;
                if (a.y != b.y) return a.y < b.y;
                if (a.z != b.z) return a.z < b.z;
                return x < y;
            };
            std::sort(anchors.begin(), anchors.end(), position_less);
            anchors.erase(std::unique(anchors.begin(), anchors.end(),
                                      [&](std::uint32_t x, std::uint32_t y) {
                                          return rest_at(x) == rest_at(y);
                                      }),
                          anchors.end());
            anchor_s.clear();
            double lo = std::numeric_limits<double>::infinity(), hi = -lo;
            for (std::uint32_t v : anchors) {
                anchor_s.push_back(arc_position(skeleton, rest_at(v)));
                lo = std::min(lo, anchor_s.back()), hi = std::max(hi, anchor_s.back());
            }
            const double middle = 0.5 * (lo + hi);
            stretch.first_anchor = static_cast<std::uint32_t>(stretch_anchors.size());
            stretch.anchor_count = static_cast<std::uint32_t>(anchors.size());
            for (int upper = 0; upper < 2; ++upper)
                for (std::size_t a = 0; a < anchors.size(); ++a)
                    if ((anchor_s[a] > middle) == (upper == 1)) {
                        stretch_anchors.push_back(static_cast<std::uint32_t>(
                            std::lower_bound(members.begin(), members.end(), anchors[a]) -
                            members.begin()));
                        if (upper == 0) ++stretch.lower_count;
                    }
            stretches.push_back(stretch);
        }
        i = end;
    }

    // Each edge belongs to the stretch of the first triangle that has it.
    constexpr std::uint32_t none = std::numeric_limits<std::uint32_t>::max();
    std::vector<std::uint32_t> owner(edges.size(), none);
    for (std::size_t f = 0; f < triangle_count; ++f)
        for (int k = 0; k < 3; ++k) {
            const std::uint32_t a = indices[3 * f + k], b = indices[3 * f + (k + 1) % 3];
            if (a == b) continue;
            const std::uint64_t key = std::uint64_t{std::min(a, b)} << 32 | std::max(a, b);
            const auto at = static_cast<std::size_t>(
                std::lower_bound(edge_keys.begin(), edge_keys.end(), key) - edge_keys.begin());
            if (owner[at] == none) owner[at] = stretch_of[f];
        }
    for (std::uint32_t e : owner)
        ++stretches[e].edge_count;
    std::uint32_t offset = 0;
    for (Stretch& stretch : stretches) {
        stretch.first_edge = offset;
        offset += stretch.edge_count;
        stretch.edge_count = 0;
    }
    stretch_edges.resize(edges.size());
    for (std::size_t e = 0; e < edges.size(); ++e) {
        Stretch& stretch = stretches[owner[e]];
        stretch_edges[stretch.first_edge + stretch.edge_count++] = static_cast<std::uint32_t>(e);
        if (edges[e].branch != stretch.branch) stretch.homogeneous = false;
    }

    // Frame buffers, and the grid's cell size: twice the median capsule at rest.
    capsules.resize(stretches.size());
    vertex_t.assign(stretch_vertices.size(), 0.0f);
    vertex_d2.assign(stretch_vertices.size(), 0.0f);
    frame_scale = 0.0f;
    for (float x : rest)
        frame_scale = std::max(frame_scale, std::abs(x));
    const float pad = 1e-5f * frame_scale + 1e-7f;
    for (std::size_t i = 0; i < stretches.size(); ++i)
        bound_stretch(i, rest.data(), pad);
    std::vector<double> sizes;
    for (const Capsule& c : capsules)
        sizes.push_back(glm::length(c.a1 - c.a0) + 2.0 * c.radius);
    std::nth_element(sizes.begin(), sizes.begin() + sizes.size() / 2, sizes.end());
    const double median = sizes[sizes.size() / 2];
    cell_size = median > 0.0 ? static_cast<float>(2.0 * median) : 1.0f;
    const std::size_t cell_capacity = 8 * stretches.size() + 1024;
    buckets.assign(cell_capacity + 1, 0);
    fill.assign(cell_capacity + 1, 0);
    grid.resize(16 * stretches.size() + 64);
    thread_pairs.resize(static_cast<std::size_t>(threads));
    for (std::vector<std::uint64_t>& pairs : thread_pairs)
        pairs.reserve(2 * stretches.size() + 256);
    partner_first.assign(stretches.size() + 1, 0);
    partners.reserve(4 * stretches.size() + 256);
    active.reserve(stretches.size());
    spans.assign(edges.size(), glm::vec2(1.0f, 0.0f));
    slot_edges.resize(edges.size());
    slot_junction.assign(edges.size(), glm::vec2(1.0f, 0.0f));
    for (std::size_t k = 0; k < edges.size(); ++k) {
        const Edge& edge = slot_edges[k] = edges[stretch_edges[k]];
        if (tags.parent[edge.branch] >= 0)
            slot_junction[k] = junction_span(edge.v0, edge.v1, edge.branch);
    }
    std::vector<std::vector<std::uint32_t>> children(tags.parent.size());
    for (std::size_t b = 0; b < tags.parent.size(); ++b)
        if (tags.parent[b] >= 0)
            children[static_cast<std::size_t>(tags.parent[b])].push_back(
                static_cast<std::uint32_t>(b));
    zone_first.assign(edges.size() + 1, 0);
    for (std::size_t k = 0; k < edges.size(); ++k) {
        zone_first[k] = static_cast<std::uint32_t>(zones.size());
        for (std::uint32_t c : children[slot_edges[k].branch]) {
            const glm::vec2 j = junction_span(slot_edges[k].v0, slot_edges[k].v1, c);
            if (j.x <= j.y) zones.emplace_back(c, j);
        }
    }
    zone_first[edges.size()] = static_cast<std::uint32_t>(zones.size());
    // The ends of the parts of an edge of `stretch` outside a zone (j: its junction_span()
    // there): an edge's own end once per set (`ends`, into outer_vertices as the stretch's own
    // vertex), a point inside the edge always (into outer_points).
    std::vector<std::uint32_t> ends;
    const auto add_parts = [&](const Stretch& stretch, const Edge& edge, glm::vec2 j) {
        const auto add = [&](float a, float b) {
            for (const float f : {a, b}) {
                if (f == 0.0f || f == 1.0f) {
                    const std::uint32_t v = f == 0.0f ? edge.v0 : edge.v1;
                    if (std::find(ends.begin(), ends.end(), v) != ends.end()) continue;
                    ends.push_back(v);
                    const auto own = stretch_vertices.begin() + stretch.first_vertex;
                    outer_vertices.push_back(static_cast<std::uint32_t>(
                        std::lower_bound(own, own + stretch.vertex_count, v) - own));
                } else {
                    outer_points.push_back({edge.v0, edge.v1, f});
                }
            }
        };
        if (!(j.x <= j.y)) {
            add(0.0f, 1.0f);
        } else if (j.x <= 0.0f) {
            if (j.y < 1.0f) add(j.y, 1.0f);
        } else if (j.y >= 1.0f) {
            add(0.0f, j.x);
        } else {
            add(0.0f, j.x);
            add(j.y, 1.0f);
        }
    };
    const auto open_set = [&] {
        ends.clear();
        PointSet set;
        set.first_vertex = static_cast<std::uint32_t>(outer_vertices.size());
        set.first_point = static_cast<std::uint32_t>(outer_points.size());
        return set;
    };
    const auto close_set = [&](PointSet& set) {
        set.vertex_count = static_cast<std::uint32_t>(outer_vertices.size()) - set.first_vertex;
        set.point_count = static_cast<std::uint32_t>(outer_points.size()) - set.first_point;
    };
    for (Stretch& stretch : stretches) {
        stretch.inside_own_junction =
            tags.parent[stretch.branch] >= 0 && inside_junction(stretch, stretch.branch);
        const std::uint32_t end = stretch.first_edge + stretch.edge_count;
        // Against each child whose zone its edges enter: the parts outside that zone.
        stretch.first_child_zone = static_cast<std::uint32_t>(child_zones.size());
        if (stretch.homogeneous)
            for (const std::uint32_t c : children[stretch.branch]) {
                bool enters = false;
                for (std::uint32_t k = stretch.first_edge; k < end && !enters; ++k)
                    for (std::uint32_t z = zone_first[k]; z < zone_first[k + 1]; ++z)
                        enters |= zones[z].first == c;
                if (!enters) continue;
                ChildZone zone;
                zone.child = c;
                zone.points = open_set();
                zone.first_span = static_cast<std::uint32_t>(child_zone_spans.size());
                for (std::uint32_t k = stretch.first_edge; k < end; ++k) {
                    glm::vec2 j(1.0f, 0.0f);
                    for (std::uint32_t z = zone_first[k]; z < zone_first[k + 1]; ++z)
                        if (zones[z].first == c) j = zones[z].second;
                    add_parts(stretch, slot_edges[k], j);
                    child_zone_spans.push_back(j);
                }
                close_set(zone.points);
                child_zones.push_back(zone);
            }
        stretch.child_zone_count =
            static_cast<std::uint32_t>(child_zones.size()) - stretch.first_child_zone;
        // The parts of its edges outside its own zone (shrunk as junction_span is).
        stretch.outer = open_set();
        if (tags.parent[stretch.branch] < 0 || !stretch.homogeneous) continue;
        stretch.outer_whole = true;  // no edge enters the zone: the parts are the edges
        for (std::uint32_t k = stretch.first_edge; k < end; ++k)
            if (slot_junction[k].x <= slot_junction[k].y) stretch.outer_whole = false;
        if (stretch.outer_whole) continue;
        for (std::uint32_t k = stretch.first_edge; k < end; ++k)
            add_parts(stretch, slot_edges[k], slot_junction[k]);
        close_set(stretch.outer);
    }
    stretch_branch.resize(stretches.size());
    for (std::size_t i = 0; i < stretches.size(); ++i) {
        stretch_branch[i] = stretches[i].branch;
        bound_stretch(i, rest.data(), pad);
    }
}

// Stretch i's capsule: the axis from the mean of its lower anchors to the mean of its upper
// ones, the radius its vertices' largest distance from that axis, padded for rounding.
std::size_t CollisionDetector::Impl::bound_stretch(std::size_t i, const float* p, float pad) {
    const Stretch& s = stretches[i];
    // Its vertices, read once into columns (a stretch of a generated tube has a few dozen).
    constexpr std::uint32_t local_capacity = 128;
    float x[local_capacity], y[local_capacity], z[local_capacity];
    const std::uint32_t n = s.vertex_count;
    const bool gathered = n <= local_capacity;
    if (gathered)
        for (std::uint32_t k = 0; k < n; ++k) {
            const float* v = p + 3 * std::size_t{stretch_vertices[s.first_vertex + k]};
            x[k] = v[0], y[k] = v[1], z[k] = v[2];
        }
    const auto vertex = [&](std::uint32_t k) {
        return gathered ? glm::vec3(x[k], y[k], z[k])
                        : load3(p + 3 * std::size_t{stretch_vertices[s.first_vertex + k]});
    };
    glm::vec3 lower(0.0f), upper(0.0f);
    for (std::uint32_t k = 0; k < s.lower_count; ++k)
        lower += vertex(stretch_anchors[s.first_anchor + k]);
    for (std::uint32_t k = s.lower_count; k < s.anchor_count; ++k)
        upper += vertex(stretch_anchors[s.first_anchor + k]);
    const std::uint32_t upper_count = s.anchor_count - s.lower_count;
    if (s.lower_count == 0 || upper_count == 0) {
        lower = upper = (lower + upper) / static_cast<float>(std::max(s.anchor_count, 1u));
    } else {
        lower /= static_cast<float>(s.lower_count);
        upper /= static_cast<float>(upper_count);
    }
    const glm::vec3 axis = upper - lower;
    const float axis2 = glm::dot(axis, axis);
    const float inverse = axis2 > 0.0f ? 1.0f / axis2 : 0.0f;
    // The largest squared distance of a vertex from the axis, four or eight at a time.
    // (Kept per vertex for bound_points().)
    float radius2 = 0.0f;
    float* own_t = vertex_t.data() + s.first_vertex;
    float* own_d2 = vertex_d2.data() + s.first_vertex;
    if (gathered) {
#pragma omp simd reduction(max : radius2)
        for (std::uint32_t k = 0; k < n; ++k) {
            const float dx = x[k] - lower.x, dy = y[k] - lower.y, dz = z[k] - lower.z;
            float t = (dx * axis.x + dy * axis.y + dz * axis.z) * inverse;
            t = t < 0.0f ? 0.0f : t;
            t = t > 1.0f ? 1.0f : t;
            const float gx = dx - t * axis.x, gy = dy - t * axis.y, gz = dz - t * axis.z;
            const float d2 = gx * gx + gy * gy + gz * gz;
            own_t[k] = t;
            own_d2[k] = d2;
            radius2 = radius2 > d2 ? radius2 : d2;
        }
    } else {
        for (std::uint32_t k = 0; k < n; ++k) {
            const glm::vec3 d = vertex(k) - lower;
            const float t = std::clamp(glm::dot(d, axis) * inverse, 0.0f, 1.0f);
            const glm::vec3 gap = d - t * axis;
            own_t[k] = t;
            own_d2[k] = glm::dot(gap, gap);
            radius2 = std::max(radius2, own_d2[k]);
        }
    }
    Capsule& c = capsules[i];
    c.a0 = lower;
    c.a1 = upper;
    c.radius = std::sqrt(radius2) * (1.0f + 1e-5f) + pad;
    c.outer_radius = c.radius;
    c.outer_a0 = lower;
    c.outer_a1 = upper;
    if (!s.outer_whole) {
        const PartBound outer = bound_points(c, s, s.outer, p, pad);
        c.outer_radius = outer.radius;
        c.outer_a0 = outer.a0;
        c.outer_a1 = outer.a1;
    }
    c.box_lo = glm::min(lower, upper) - c.radius;
    c.box_hi = glm::max(lower, upper) + c.radius;
    return place(c);
}

// A capsule round the points of `set` (of stretch s, whose capsule is c) at the frame's positions:
// round the part of c's axis they project to, its radius their largest distance from it, padded
// for rounding (each point is within that radius of its own place on the axis, and the ends are
// rounded). The stretch's own vertices come with their place and distance (bound_stretch()).
// No points: a point capsule at the axis's start, of radius 2·pad.
PartBound CollisionDetector::Impl::bound_points(const Capsule& c, const Stretch& s,
                                                const PointSet& set, const float* p,
                                                float pad) const {
    const glm::vec3 axis = c.a1 - c.a0;
    const float axis2 = glm::dot(axis, axis);
    const float inverse = axis2 > 0.0f ? 1.0f / axis2 : 0.0f;
    float outer2 = 0.0f, t_lo = 1.0f, t_hi = 0.0f;
    const float* own_t = vertex_t.data() + s.first_vertex;
    const float* own_d2 = vertex_d2.data() + s.first_vertex;
    const std::uint32_t* own = outer_vertices.data() + set.first_vertex;
    for (std::uint32_t k = 0; k < set.vertex_count; ++k) {
        const float t = own_t[own[k]];
        outer2 = std::max(outer2, own_d2[own[k]]);
        t_lo = std::min(t_lo, t), t_hi = std::max(t_hi, t);
    }
    for (std::uint32_t k = 0; k < set.point_count; ++k) {
        const EdgePoint& e = outer_points[set.first_point + k];
        const glm::vec3 a = load3(p + 3 * std::size_t{e.v0});
        const glm::vec3 v = a + e.fraction * (load3(p + 3 * std::size_t{e.v1}) - a);
        const float t = std::clamp(glm::dot(v - c.a0, axis) * inverse, 0.0f, 1.0f);
        const glm::vec3 gap = v - (c.a0 + t * axis);
        outer2 = std::max(outer2, glm::dot(gap, gap));
        t_lo = std::min(t_lo, t), t_hi = std::max(t_hi, t);
    }
    PartBound bound;
    bound.radius = std::sqrt(outer2) * (1.0f + 1e-5f) + 2.0f * pad;
    if (t_lo <= t_hi) {
        bound.a0 = c.a0 + t_lo * axis;
        bound.a1 = c.a0 + t_hi * axis;
    } else {
        bound.a0 = bound.a1 = c.a0;  // no part: nothing to meet
    }
    return bound;
}

// This frame's grid: a uniform grid over the vertices' bounds (scan_positions() found them),
// cells of the rest pose's size, doubled until they fit the buffers; cells in x-fastest order,
// so that neighbouring cells lie together in memory. A capsule's box reaching past the bounds
// is clamped to the border cells, which keeps every pair of overlapping boxes in a common cell.
void CollisionDetector::Impl::plan_grid() {
    const double cells_available = double(buckets.size() - 1);
    grid_origin = frame_lo;
    for (float size = cell_size;; size *= 2.0f) {
        grid_inverse = std::isfinite(size) ? 1.0f / size : 0.0f;
        double cells = 1.0;
        for (int axis = 0; axis < 3; ++axis) {
            grid_last[axis] = cell_of(frame_hi[axis], frame_lo[axis], grid_inverse, 1 << 20);
            cells *= double(grid_last[axis]) + 1.0;
        }
        if (cells <= cells_available || grid_inverse == 0.0f) break;
    }
}

// The cells of capsule c's box (c.cell_lo, c.cell_hi); returns how many.
std::size_t CollisionDetector::Impl::place(Capsule& c) const {
    std::size_t n = 1;
    for (int axis = 0; axis < 3; ++axis) {
        c.cell_lo[axis] = cell_of(c.box_lo[axis], grid_origin[axis], grid_inverse, grid_last[axis]);
        c.cell_hi[axis] = cell_of(c.box_hi[axis], grid_origin[axis], grid_inverse, grid_last[axis]);
        n *= std::size_t(c.cell_hi[axis] - c.cell_lo[axis]) + 1;
    }
    return n;
}

// The capsules' boxes into the grid's cells (`entries` of them in all, by place()).
void CollisionDetector::Impl::build_grid(std::size_t entries) {
    // Rarely (a frame whose capsules are much larger than at rest) the entries do not fit:
    // larger cells until they do.
    for (float size = 2.0f / grid_inverse; entries > grid.size() && grid_inverse > 0.0f;
         size *= 2.0f) {
        grid_inverse = std::isfinite(size) ? 1.0f / size : 0.0f;
        for (int axis = 0; axis < 3; ++axis)
            grid_last[axis] = cell_of(frame_hi[axis], frame_lo[axis], grid_inverse, 1 << 20);
        entries = 0;
        for (Capsule& c : capsules)
            entries += place(c);
    }
    const auto nx = std::uint32_t(grid_last[0]) + 1, ny = std::uint32_t(grid_last[1]) + 1;
    grid_nx = nx;
    grid_ny = ny;
    const auto cell = [&](std::int32_t i, std::int32_t j, std::int32_t k) {
        return (std::uint32_t(k) * ny + std::uint32_t(j)) * nx + std::uint32_t(i);
    };
    grid_cells = std::size_t{nx} * ny * (std::size_t(grid_last[2]) + 1);
    const std::size_t used = grid_cells + 1;
    std::fill(buckets.begin(), buckets.begin() + static_cast<std::ptrdiff_t>(used), 0u);
    for (const Capsule& c : capsules)
        for (std::int32_t k = c.cell_lo[2]; k <= c.cell_hi[2]; ++k)
            for (std::int32_t j = c.cell_lo[1]; j <= c.cell_hi[1]; ++j)
                for (std::int32_t i = c.cell_lo[0]; i <= c.cell_hi[0]; ++i)
                    ++buckets[cell(i, j, k) + 1];
    for (std::size_t b = 1; b < used; ++b)
        buckets[b] += buckets[b - 1];
    std::copy(buckets.begin(), buckets.begin() + static_cast<std::ptrdiff_t>(used), fill.begin());
    for (std::size_t s = 0; s < capsules.size(); ++s) {
        const Capsule& c = capsules[s];
        const Stretch& stretch = stretches[s];
        GridEntry entry;
        entry.box_lo = c.box_lo;
        entry.box_hi = c.box_hi;
        entry.stretch = static_cast<std::uint32_t>(s);
        entry.key = stretch.homogeneous ? stretch.branch
                                        : (std::uint32_t{1} << 31) | static_cast<std::uint32_t>(s);
        std::copy(c.cell_lo, c.cell_lo + 3, entry.cell_lo);
        for (std::int32_t k = c.cell_lo[2]; k <= c.cell_hi[2]; ++k)
            for (std::int32_t j = c.cell_lo[1]; j <= c.cell_hi[1]; ++j)
                for (std::int32_t i = c.cell_lo[0]; i <= c.cell_hi[0]; ++i)
                    grid[fill[cell(i, j, k)]++] = entry;
    }
}

// The pairs of stretches whose capsules meet, from the grid's cells [first_cell, end_cell):
// two entries of one cell whose boxes overlap, counted in the first cell both boxes cover (so
// each pair once), of different branches unless one of them has edges of another, and whose
// axes come within the two radii. Each pair goes into `out` both ways round.
void CollisionDetector::Impl::find_pairs(std::size_t first_cell, std::size_t end_cell,
                                         const float* p, std::vector<std::uint64_t>& out) {
    // The cell's coordinates, stepped along (no division per cell).
    auto i = static_cast<std::int32_t>(first_cell % grid_nx);
    auto j = static_cast<std::int32_t>((first_cell / grid_nx) % grid_ny);
    auto k = static_cast<std::int32_t>(first_cell / (std::size_t{grid_nx} * grid_ny));
    const auto nx = static_cast<std::int32_t>(grid_nx), ny = static_cast<std::int32_t>(grid_ny);
    for (std::size_t c = first_cell; c < end_cell; ++c) {
        if (c > first_cell && ++i == nx) {
            i = 0;
            if (++j == ny) j = 0, ++k;
        }
        const std::uint32_t first = buckets[c], last = buckets[c + 1];
        for (std::uint32_t at = first; at + 1 < last; ++at) {
            const GridEntry& x = grid[at];
            for (std::uint32_t other = at + 1; other < last; ++other) {
                const GridEntry& y = grid[other];
                if (x.key == y.key || x.box_hi.x < y.box_lo.x || y.box_hi.x < x.box_lo.x ||
                    x.box_hi.y < y.box_lo.y || y.box_hi.y < x.box_lo.y || x.box_hi.z < y.box_lo.z ||
                    y.box_hi.z < x.box_lo.z)
                    continue;
                if (std::max(x.cell_lo[0], y.cell_lo[0]) != i ||
                    std::max(x.cell_lo[1], y.cell_lo[1]) != j ||
                    std::max(x.cell_lo[2], y.cell_lo[2]) != k)
                    continue;  // counted in another cell
                const Capsule &a = capsules[x.stretch], &b = capsules[y.stretch];
                const double reach = double(a.radius) + double(b.radius);
                if (segment_distance2(a.a0, a.a1, b.a0, b.a1) > reach * reach) continue;
                if (may_meet(x.stretch, y.stretch, p))
                    out.push_back(std::uint64_t{x.stretch} << 32 | y.stretch);
                if (may_meet(y.stretch, x.stretch, p))
                    out.push_back(std::uint64_t{y.stretch} << 32 | x.stretch);
            }
        }
    }
}

// Whether stretch a's edges may cross stretch b's triangles, their capsules meeting: not if b
// is of a's branch or the two cross at rest, nor if a is a child of b's branch whose edges'
// parts outside its junction zone (Capsule::outer_radius) keep clear of b, or a stretch of
// b's parent whose edges' parts outside b's zone (ChildZone) do. A stretch with edges of
// another branch is left to meet(), edge by edge.
bool CollisionDetector::Impl::may_meet(std::uint32_t a, std::uint32_t b, const float* p) const {
    const Stretch &s = stretches[a], &t = stretches[b];
    if (!s.homogeneous) return true;
    if (t.branch == s.branch || tags.rest_pair(s.branch, t.branch)) return false;
    const Capsule &mine = capsules[a], &theirs = capsules[b];
    if (tags.parent[s.branch] == static_cast<std::int32_t>(t.branch)) {
        if (s.inside_own_junction) return false;
        const double outer = double(mine.outer_radius) + double(theirs.radius);
        return segment_distance2(mine.outer_a0, mine.outer_a1, theirs.a0, theirs.a1) <=
               outer * outer;
    }
    if (tags.parent[t.branch] == static_cast<std::int32_t>(s.branch)) {
        const std::uint32_t end = s.first_child_zone + s.child_zone_count;
        for (std::uint32_t z = s.first_child_zone; z < end; ++z) {
            const ChildZone& zone = child_zones[z];
            if (zone.child != t.branch) continue;
            const PartBound outer =
                bound_points(mine, s, zone.points, p, 1e-5f * frame_scale + 1e-7f);
            const double reach = double(outer.radius) + double(theirs.radius);
            return segment_distance2(outer.a0, outer.a1, theirs.a0, theirs.a1) <= reach * reach;
        }
    }
    return true;
}

// The threads' pairs by stretch (partner_first, partners), and the stretches with any.
void CollisionDetector::Impl::collect_partners() {
    std::fill(partner_first.begin(), partner_first.end(), 0u);
    std::size_t total = 0;
    for (const std::vector<std::uint64_t>& pairs : thread_pairs) {
        total += pairs.size();
        for (const std::uint64_t pair : pairs)
            ++partner_first[(pair >> 32) + 1];
    }
    active.clear();
    for (std::size_t s = 0; s < stretches.size(); ++s) {
        if (partner_first[s + 1] != 0) active.push_back(static_cast<std::uint32_t>(s));
        partner_first[s + 1] += partner_first[s];
    }
    partners.resize(total);
    for (const std::vector<std::uint64_t>& pairs : thread_pairs)
        for (const std::uint64_t pair : pairs)
            partners[--partner_first[(pair >> 32) + 1]] = static_cast<std::uint32_t>(pair);
    // partner_first[s + 1] now holds the start of stretch s: shift back.
    for (std::size_t s = 0; s < stretches.size(); ++s)
        partner_first[s] = partner_first[s + 1];
    partner_first[stretches.size()] = static_cast<std::uint32_t>(total);
}

// The junction interval of the rest edge r0–r1 in the zone of branch `child`: the fractions
// along it within the zone, shrunk (0.99 of the squared radius, 1e-4 of the edge at each end)
// so that the filter surely rejects every crossing there. Empty (lo > hi) if none.
glm::vec2 CollisionDetector::Impl::junction_span(std::uint32_t v0, std::uint32_t v1,
                                                 std::size_t child) const {
    const glm::dvec3 r0 = dvec(load3(rest.data() + 3 * std::size_t{v0}));
    const glm::dvec3 g = r0 - dvec(tags.junction_point[child]);
    const glm::dvec3 h = dvec(load3(rest.data() + 3 * std::size_t{v1})) - r0;
    double lo, hi;
    if (!quadratic_interval(glm::dot(h, h), glm::dot(g, h),
                            glm::dot(g, g) - 0.99 * double(tags.junction_radius2[child]), lo, hi))
        return {1.0f, 0.0f};
    lo = std::max(lo + 1e-4, -1.0), hi = std::min(hi - 1e-4, 2.0);
    if (!(lo <= hi)) return {1.0f, 0.0f};
    // Rounded inwards to float.
    auto l = static_cast<float>(lo), h2 = static_cast<float>(hi);
    if (double(l) < lo) l = std::nextafter(l, 2.0f);
    if (double(h2) > hi) h2 = std::nextafter(h2, -1.0f);
    return {l, h2};
}

// Whether every vertex of the stretch lies (at rest) well inside the junction zone of branch
// `child` (0.97 of its squared radius): then the filter rejects every crossing of its edges
// with the triangles of that junction's other branch.
bool CollisionDetector::Impl::inside_junction(const Stretch& s, std::size_t child) const {
    const glm::vec3 centre = tags.junction_point[child];
    const float r2 = 0.97f * tags.junction_radius2[child];
    for (std::uint32_t k = 0; k < s.vertex_count; ++k) {
        const glm::vec3 d =
            load3(rest.data() + 3 * std::size_t{stretch_vertices[s.first_vertex + k]}) - centre;
        if (!(glm::dot(d, d) < r2)) return false;
    }
    return true;
}

// The spans of one stretch's edges that must be traced: the hull, over the other branches'
// stretches whose capsules meet its own (its partners this frame), of the part of the edge
// inside that capsule, less the junction zone where the two are parent and child. A crossing
// lies on a triangle inside its stretch's capsule, so none is left out; the span's ends are
// widened by 1e-3 of the edge.
void CollisionDetector::Impl::find_spans(std::uint32_t stretch, const float* p) {
    const Stretch& s = stretches[stretch];
    std::fill_n(spans.begin() + s.first_edge, s.edge_count, glm::vec2(1.0f, 0.0f));  // empty
    // The edges' ends, read once for all the partners (in blocks, for a long stretch).
    EdgeBlock block;
    for (std::uint32_t done = 0; done < s.edge_count; done += EdgeBlock::capacity) {
        block.first_slot = s.first_edge + done;
        block.count = std::min(s.edge_count - done, EdgeBlock::capacity);
        for (std::uint32_t k = 0; k < block.count; ++k) {
            const Edge& edge = slot_edges[block.first_slot + k];
            const float* a = p + 3 * std::size_t{edge.v0};
            const float* b = p + 3 * std::size_t{edge.v1};
            for (int c = 0; c < 3; ++c) {
                block.p0[c][k] = a[c];
                block.p1[c][k] = b[c];
            }
        }
        for (std::uint32_t at = partner_first[stretch]; at < partner_first[stretch + 1]; ++at)
            meet(s, partners[at], block);
    }
}

// One stretch's edges against the capsule of another branch's stretch: widens their spans.
void CollisionDetector::Impl::meet(const Stretch& s, std::uint32_t other, const EdgeBlock& block) {
    const std::uint32_t their_branch = stretch_branch[other];
    const Capsule& theirs = capsules[other];
    const bool skip = their_branch == s.branch || tags.rest_pair(s.branch, their_branch);
    // find_pairs() has tested the two capsules, and may_meet() the pair as a whole.
    if (skip && s.homogeneous) return;
    // Parent and child: the junction zone of the child.
    std::int64_t pair_child = -1;
    if (tags.parent[s.branch] == static_cast<std::int32_t>(their_branch))
        pair_child = s.branch;
    else if (tags.parent[their_branch] == static_cast<std::int32_t>(s.branch))
        pair_child = their_branch;
    // A stretch of the parent against its child: its edges' spans in the child's zone, by slot
    // (none: no edge enters the zone). A stretch with edges of other branches looks them up
    // edge by edge below.
    const glm::vec2* child_spans = nullptr;  // from slot s.first_edge
    if (s.homogeneous && pair_child == their_branch)
        for (std::uint32_t z = s.first_child_zone; z < s.first_child_zone + s.child_zone_count; ++z)
            if (child_zones[z].child == their_branch)
                child_spans = child_zone_spans.data() + child_zones[z].first_span;
    // Rounding of the sub-segments below: well within this.
    const float reach_pad = 1e-5f * frame_scale + 1e-7f;
    // First the edges whose box meets the capsule's (a part of an edge lies in the edge's box),
    // all at once.
    bool near_box[EdgeBlock::capacity];
    {
        const glm::vec3 lo = theirs.box_lo - reach_pad, hi = theirs.box_hi + reach_pad;
        for (std::uint32_t k = 0; k < block.count; ++k) {
            const bool below = (block.p0[0][k] < lo.x && block.p1[0][k] < lo.x) |
                               (block.p0[1][k] < lo.y && block.p1[1][k] < lo.y) |
                               (block.p0[2][k] < lo.z && block.p1[2][k] < lo.z);
            const bool above = (block.p0[0][k] > hi.x && block.p1[0][k] > hi.x) |
                               (block.p0[1][k] > hi.y && block.p1[1][k] > hi.y) |
                               (block.p0[2][k] > hi.z && block.p1[2][k] > hi.z);
            near_box[k] = !(below | above);
        }
    }
    for (std::uint32_t k = 0; k < block.count; ++k) {
        if (!near_box[k]) continue;
        const std::uint32_t slot = block.first_slot + k;
        const Edge& edge = slot_edges[slot];
        std::int64_t child = pair_child;
        if (edge.branch != s.branch) {
            if (edge.branch == their_branch || tags.rest_pair(edge.branch, their_branch)) continue;
            child = -1;
            if (tags.parent[edge.branch] == static_cast<std::int32_t>(their_branch))
                child = edge.branch;
            else if (tags.parent[their_branch] == static_cast<std::int32_t>(edge.branch))
                child = their_branch;
        } else if (skip) {
            continue;
        }
        glm::vec2 junction(1.0f, 0.0f);
        if (child >= 0) {
            if (child == edge.branch) {
                junction = slot_junction[slot];
            } else if (s.homogeneous) {
                if (child_spans) junction = child_spans[slot - s.first_edge];
            } else {
                for (std::uint32_t z = zone_first[slot]; z < zone_first[slot + 1]; ++z)
                    if (zones[z].first == child) junction = zones[z].second;
            }
            if (junction.x <= 0.0f && junction.y >= 1.0f) continue;  // all inside the zone
        }
        const glm::vec3 p0(block.p0[0][k], block.p0[1][k], block.p0[2][k]);
        const glm::vec3 p1(block.p1[0][k], block.p1[1][k], block.p1[2][k]);
        // A quick test first: does a part of the edge outside the zone come within reach of
        // the capsule (its box, then its axis)?
        glm::vec2 outside[2] = {{0.0f, 1.0f}, {1.0f, 0.0f}};
        if (junction.x <= junction.y) {
            if (junction.x <= 0.0f) {
                outside[0].x = junction.y;
            } else if (junction.y >= 1.0f) {
                outside[0].y = junction.x;
            } else {
                outside[0].y = junction.x;
                outside[1] = {junction.y, 1.0f};
            }
        }
        bool near = false;
        for (const glm::vec2 part : outside) {
            if (near || !(part.x <= part.y)) continue;
            const glm::vec3 q0 = p0 + part.x * (p1 - p0), q1 = p0 + part.y * (p1 - p0);
            if (glm::any(glm::lessThan(glm::max(q0, q1), theirs.box_lo - reach_pad)) ||
                glm::any(glm::greaterThan(glm::min(q0, q1), theirs.box_hi + reach_pad)))
                continue;
            const double within = double(theirs.radius) + double(reach_pad);
            near = segment_distance2(q0, q1, theirs.a0, theirs.a1) <= within * within;
        }
        if (!near) continue;
        Interval part = capsule_interval(p0, p1 - p0, theirs);
        if (part.empty()) continue;
        if (junction.x <= junction.y) {
            const double lo = junction.x, hi = junction.y;
            if (lo <= part.lo && hi >= part.hi) continue;
            if (lo <= part.lo && hi > part.lo)
                part.lo = hi;
            else if (hi >= part.hi && lo < part.hi)
                part.hi = lo;
        }
        glm::vec2& span = spans[slot];
        span.x = std::min(span.x, static_cast<float>(part.lo) - 1e-3f);
        span.y = std::max(span.y, static_cast<float>(part.hi) + 1e-3f);
    }
}

// Copies a thread's gathered rays and crossings into the frame's buffers (one slot range each
// from the shared counters); what does not fit is counted, not kept.
void CollisionDetector::Impl::flush(RayOutput& out) {
    if (out.ray_count > 0) {
        const std::uint64_t at = traced_count.fetch_add(out.ray_count, std::memory_order_relaxed);
        for (std::uint32_t i = 0; i < out.ray_count && at + i < traced_rays.size(); ++i)
            traced_rays[at + i] = out.rays[i];
        out.ray_count = 0;
    }
    if (out.crossing_count > 0) {
        const std::uint64_t at =
            crossing_count.fetch_add(out.crossing_count, std::memory_order_relaxed);
        for (std::uint32_t i = 0; i < out.crossing_count && at + i < crossings.size(); ++i)
            crossings[at + i] = out.crossings[i];
        out.crossing_count = 0;
    }
}

// Traces edge e over the fraction `span` of its length (within the end margins) and records the
// crossings its filter collected. Thread-safe (one `out` per thread). Returns whether a ray was
// cast.
bool CollisionDetector::Impl::trace(std::size_t e, glm::vec2 span, const float* p, RayOutput& out,
                                    bool record) {
    const Edge& edge = edges[e];
    const auto [p0, dir, length] = edge_segment(p, edge);
    if (!(length > 0.0f)) return false;
    RayContext ray;
    rtcInitIntersectContext(&ray.base);
    ray.base.filter = collect_crossings;
    ray.tags = &tags;
    ray.branch = edge.branch;
    ray.rest0 = load3(rest.data() + 3 * std::size_t{edge.v0});
    ray.rest1 = load3(rest.data() + 3 * std::size_t{edge.v1});
    ray.length = length;
    RTCRayHit hit = edge_ray(p0, dir, length, span);
    if (!(hit.ray.tnear <= hit.ray.tfar)) return false;
    if (record) {
        if (out.ray_count == RayOutput::ray_capacity) flush(out);
        out.rays[out.ray_count++] = TracedRay{static_cast<std::uint32_t>(e), span};
    }
    // An any-hit traversal: the filter rejects every hit, so the ray's tfar never shrinks and
    // a closest-hit traversal's near-to-far ordering of the boxes would buy nothing (the same
    // crossings, the same t, u, v: Embree runs the same triangle test).
    rtcOccluded1(scene, &ray.base, &hit.ray);
    if (ray.overflow) lost.fetch_add(ray.overflow, std::memory_order_relaxed);
    if (ray.count == 0) return true;

    // In (t, triangle) order along the edge, then each crossing's depth from the stretch inside.
    const auto before = [&](std::uint32_t x, std::uint32_t y) {
        return ray.t[x] < ray.t[y] || (ray.t[x] == ray.t[y] && ray.triangle[x] < ray.triangle[y]);
    };
    for (std::uint32_t i = 1; i < ray.count; ++i)
        for (std::uint32_t j = i; j > 0 && before(j, j - 1); --j) {
            std::swap(ray.t[j], ray.t[j - 1]);
            std::swap(ray.triangle[j], ray.triangle[j - 1]);
            std::swap(ray.u[j], ray.u[j - 1]);
            std::swap(ray.v[j], ray.v[j - 1]);
        }
    glm::vec3 normal[max_hits_per_ray];
    bool entering[max_hits_per_ray];
    for (std::uint32_t i = 0; i < ray.count; ++i) {
        const std::uint32_t* tri = indices.data() + 3 * std::size_t{ray.triangle[i]};
        const glm::vec3 a = load3(p + 3 * std::size_t{tri[0]});
        const glm::vec3 n = glm::cross(load3(p + 3 * std::size_t{tri[1]}) - a,
                                       load3(p + 3 * std::size_t{tri[2]}) - a);
        const float n_length = glm::length(n);
        normal[i] = n_length > 0.0f ? n / n_length : glm::vec3(0.0f);
        entering[i] = glm::dot(dir, normal[i]) < 0.0f;
    }
    for (std::uint32_t i = 0; i < ray.count; ++i) {
        const std::uint32_t other = tags.triangle_branch[ray.triangle[i]];
        float inside = entering[i] ? length - ray.t[i] : ray.t[i];
        if (entering[i]) {
            for (std::uint32_t j = i + 1; j < ray.count; ++j)
                if (tags.triangle_branch[ray.triangle[j]] == other && !entering[j]) {
                    inside = 0.5f * (ray.t[j] - ray.t[i]);
                    break;
                }
        } else {
            for (std::uint32_t j = i; j-- > 0;)
                if (tags.triangle_branch[ray.triangle[j]] == other && entering[j]) {
                    inside = 0.5f * (ray.t[i] - ray.t[j]);
                    break;
                }
        }
        Crossing c;
        c.edge = static_cast<std::uint32_t>(e);
        c.triangle = ray.triangle[i];
        c.t = ray.t[i];
        c.point = p0 + ray.t[i] * dir;
        // No point of a branch is deeper below its surface than its radius: this bounds the
        // estimate where an exit was missed (a twisted, strongly deformed stretch).
        c.depth = std::min(inside * std::abs(glm::dot(dir, normal[i])), tags.max_radius[other]);
        const std::uint32_t inside_vertex = entering[i] ? edge.v1 : edge.v0;
        const std::uint32_t* tri = indices.data() + 3 * std::size_t{ray.triangle[i]};
        std::uint32_t nearest = tri[0];
        float nearest2 = std::numeric_limits<float>::infinity();
        for (int k = 0; k < 3; ++k) {
            const glm::vec3 q = load3(p + 3 * std::size_t{tri[k]}) - c.point;
            if (glm::dot(q, q) < nearest2) {
                nearest2 = glm::dot(q, q);
                nearest = tri[k];
            }
        }
        // The crossing point as each surface has it: along the edge, and in the triangle
        // (Embree's u, v: the point is (1 − u − v)·p0 + u·p1 + v·p2).
        const float along = std::clamp(ray.t[i] / length, 0.0f, 1.0f);
        const ContactPoint on_edge{{edge.v0, edge.v1, edge.v0}, {1.0f - along, along, 0.0f}};
        const ContactPoint on_triangle{{tri[0], tri[1], tri[2]},
                                       {1.0f - ray.u[i] - ray.v[i], ray.u[i], ray.v[i]}};
        // The edge's branch leaves the other's surface along that surface's normal.
        if (edge.branch < other) {
            c.a = edge.branch;
            c.b = other;
            c.push_a = normal[i];
            c.vertex_a = inside_vertex;
            c.vertex_b = nearest;
            c.on_a = on_edge;
            c.on_b = on_triangle;
        } else {
            c.a = other;
            c.b = edge.branch;
            c.push_a = -normal[i];
            c.vertex_a = nearest;
            c.vertex_b = inside_vertex;
            c.on_a = on_triangle;
            c.on_b = on_edge;
        }
        if (out.crossing_count == RayOutput::crossing_capacity) flush(out);
        out.crossings[out.crossing_count++] = c;
    }
    return true;
}

// The frame's positions: their count, any non-finite coordinate (an error naming the vertex), and
// their bounds (frame_lo, frame_hi, frame_scale). One pass, several lanes at a time.
Status CollisionDetector::Impl::scan_positions(std::span<const float> positions) {
    if (positions.size() != 3 * vertex_count)
        return error("collisions: ", positions.size(), " position floats for ", vertex_count,
                     " vertices (", 3 * vertex_count, " expected)");
    constexpr float largest = std::numeric_limits<float>::max();
    float lx = largest, ly = largest, lz = largest, hx = -largest, hy = -largest, hz = -largest;
    int bad = 0;
    const float* q = positions.data();
#pragma omp simd reduction(min : lx, ly, lz) reduction(max : hx, hy, hz) reduction(| : bad)
    for (std::size_t v = 0; v < vertex_count; ++v) {
        const float x = q[3 * v], y = q[3 * v + 1], z = q[3 * v + 2];
        bad |= int(!(std::abs(x) <= largest)) | int(!(std::abs(y) <= largest)) |
               int(!(std::abs(z) <= largest));
        lx = std::min(lx, x), ly = std::min(ly, y), lz = std::min(lz, z);
        hx = std::max(hx, x), hy = std::max(hy, y), hz = std::max(hz, z);
    }
    if (bad)
        for (std::size_t i = 0; i < positions.size(); ++i)
            if (!std::isfinite(positions[i]))
                return error("collisions: vertex ", i / 3, " has a NaN or infinite position");
    frame_lo = {lx, ly, lz};
    frame_hi = {hx, hy, hz};
    frame_scale = vertex_count == 0 ? 0.0f : std::max({-lx, -ly, -lz, hx, hy, hz});
    return ok_status();
}

// Embree's scene to the frame's (scanned) positions: copied into the shared vertex buffer, the
// tree of boxes refit (or rebuilt), from the calling thread (Embree's workers may join in).
Status CollisionDetector::Impl::commit_positions(std::span<const float> positions) {
    std::copy(positions.begin(), positions.end(), vertices.begin());
    if (geometry) {
        rtcUpdateGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0);
        rtcCommitGeometry(geometry);
    }
    rtcCommitScene(scene);
    return take_device_error("updating the scene");
}

Status CollisionDetector::update_scene(std::span<const float> positions) {
    if (Status s = impl_->scan_positions(positions); !s) return s;
    return impl_->commit_positions(positions);
}

Status CollisionDetector::check(std::span<const float> positions, FrameCollisions& out) {
    Impl& d = *impl_;
    out.contacts.clear();
    out.rays = 0;
    out.traced = 0;
    out.crossings = 0;
    out.truncated = false;
    if (Status s = d.scan_positions(positions); !s) return s;
    // The broad phase reads the caller's positions (the same floats as Embree's copy), so it
    // need not wait for the scene.
    const float* p = positions.data();
    std::uint64_t traced = 0;
    // Every edge, whole: without the broad phase, or for a frame so large (|x| ≥ 1e15 m) that
    // its capsules' squared radii could overflow.
    if (d.stretches.empty() || !(d.frame_scale < 1e15f) || d.tags.parent.size() < 2 ||
        !d.geometry) {
        if (Status s = d.commit_positions(positions); !s) return s;
        if (d.tags.parent.size() < 2 || !d.geometry) return ok_status();
        d.crossing_count.store(0, std::memory_order_relaxed);
        d.lost.store(0, std::memory_order_relaxed);
        d.traced_count.store(0, std::memory_order_relaxed);
        std::atomic<std::uint64_t> traced_sum{0};
        d.for_chunks(d.edges.size(), 512, [&](std::size_t first, std::size_t end, int me) {
            Impl::RayOutput& mine = d.ray_outputs[static_cast<std::size_t>(me)];
            std::uint64_t mine_traced = 0;
            for (std::size_t e = first; e < end; ++e)
                mine_traced += d.trace(e, glm::vec2(0.0f, 1.0f), p, mine) ? 1 : 0;
            d.flush(mine);
            traced_sum.fetch_add(mine_traced, std::memory_order_relaxed);
        });
        traced = traced_sum.load();
    } else {
        d.crossing_count.store(0, std::memory_order_relaxed);
        d.lost.store(0, std::memory_order_relaxed);
        d.traced_count.store(0, std::memory_order_relaxed);
        // Embree's scene is updated (the refit, called from one thread) while the other threads
        // bound the stretches, fill the grid and search the cells for pairs: the broad phase
        // reads only the positions. Each stage hands out its work in chunks from a
        // counter; the thread that completes a stage's last chunk does its serial step (the
        // grid's fill, the partner lists) and opens the next stage. The first thread that
        // would otherwise wait (for the grid, or for the partner lists) does the refit; the
        // rays wait for it. The caller's thread alone completes every stage (a helper that
        // gets no core in time takes no part), and nothing depends on who did which chunk.
        const std::size_t stretch_count = d.stretches.size();
        const float pad = 1e-5f * d.frame_scale + 1e-7f;
        d.plan_grid();
        for (std::vector<std::uint64_t>& pairs : d.thread_pairs)
            pairs.clear();
        constexpr std::size_t capsule_chunk = 128, span_chunk = 8;
        // The counters each thread takes its chunks from, on their own cache lines: a thread
        // waiting for a flag would otherwise read a line the other one keeps writing.
        struct alignas(64) Counter {
            std::atomic<std::size_t> value{0};
        };
        struct alignas(64) Flag {
            std::atomic<bool> value{false};
        };
        Counter next_capsule, capsules_done, entries, next_rows, rows_done, next_active;
        Flag grid_ready, partners_ready, commit_claimed, committed;
        std::atomic<std::uint64_t> traced_sum{0};
        Status committing = ok_status();
        const auto commit_unless_claimed = [&] {
            if (commit_claimed.value.exchange(true, std::memory_order_relaxed)) return;
            committing = d.commit_positions(positions);
            committed.value.store(true, std::memory_order_release);
        };
        auto stages = [&](int me) {
            for (;;) {
                const std::size_t first = next_capsule.value.fetch_add(capsule_chunk);
                if (first >= stretch_count) break;
                const std::size_t end = std::min(first + capsule_chunk, stretch_count);
                std::size_t mine = 0;
                for (std::size_t i = first; i < end; ++i)
                    mine += d.bound_stretch(i, p, pad);
                entries.value.fetch_add(mine, std::memory_order_relaxed);
                if (capsules_done.value.fetch_add(end - first, std::memory_order_acq_rel) +
                        (end - first) ==
                    stretch_count) {
                    d.build_grid(entries.value.load(std::memory_order_relaxed));
                    grid_ready.value.store(true, std::memory_order_release);
                }
            }
            if (!grid_ready.value.load(std::memory_order_acquire)) commit_unless_claimed();
            wait_for(grid_ready.value);
            // Pairs, a few rows of cells at a time.
            std::vector<std::uint64_t>& mine = d.thread_pairs[static_cast<std::size_t>(me)];
            const std::size_t cells = d.grid_cells, rows = 4 * std::size_t{d.grid_nx};
            const std::size_t chunks = (cells + rows - 1) / rows;
            for (;;) {
                const std::size_t chunk = next_rows.value.fetch_add(1);
                if (chunk >= chunks) break;
                d.find_pairs(chunk * rows, std::min((chunk + 1) * rows, cells), p, mine);
                if (rows_done.value.fetch_add(1, std::memory_order_acq_rel) + 1 == chunks) {
                    d.collect_partners();
                    partners_ready.value.store(true, std::memory_order_release);
                }
            }
            if (!partners_ready.value.load(std::memory_order_acquire)) commit_unless_claimed();
            wait_for(partners_ready.value);
            commit_unless_claimed();
            wait_for(committed.value);
            Impl::RayOutput& gathered = d.ray_outputs[static_cast<std::size_t>(me)];
            std::uint64_t mine_traced = 0;
            const std::size_t active_count = d.active.size();
            for (;;) {
                const std::size_t first = next_active.value.fetch_add(span_chunk);
                if (first >= active_count) break;
                const std::size_t end = std::min(first + span_chunk, active_count);
                for (std::size_t i = first; i < end; ++i) {
                    const std::uint32_t stretch = d.active[i];
                    d.find_spans(stretch, p);
                    const Stretch& s = d.stretches[stretch];
                    for (std::uint32_t slot = s.first_edge; slot < s.first_edge + s.edge_count;
                         ++slot)
                        if (d.spans[slot].x <= d.spans[slot].y)
                            mine_traced +=
                                d.trace(d.stretch_edges[slot], d.spans[slot], p, gathered) ? 1 : 0;
                }
            }
            d.flush(gathered);
            traced_sum.fetch_add(mine_traced, std::memory_order_relaxed);
        };
        d.helpers.run(stages);
        if (!committing) return committing;
        traced = traced_sum.load();
    }
    if (Status s = d.take_device_error("tracing"); !s) return s;

    const std::uint64_t found = d.crossing_count.load() + d.lost.load();
    const std::size_t kept = static_cast<std::size_t>(
        std::min<std::uint64_t>(d.crossing_count.load(), d.crossings.size()));
    out.rays = d.edges.size();
    out.traced = traced;
    out.crossings = found;
    out.truncated = found > kept;
    // A total order, so the contacts do not depend on which thread found what first.
    std::sort(d.crossings.begin(), d.crossings.begin() + static_cast<std::ptrdiff_t>(kept),
              crossing_before);
    for (std::size_t i = 0; i < kept;) {
        std::size_t end = i;
        BranchContact contact;
        contact.branch_a = d.crossings[i].a;
        contact.branch_b = d.crossings[i].b;
        glm::vec3 sum(0.0f), push(0.0f);
        float deepest = -1.0f;
        for (; end < kept && d.crossings[end].a == contact.branch_a &&
               d.crossings[end].b == contact.branch_b;
             ++end) {
            const Crossing& c = d.crossings[end];
            sum += c.point;
            push += (c.depth + 1e-6f) * c.push_a;
            if (c.depth > deepest) {
                deepest = c.depth;
                contact.depth = c.depth;
                contact.vertex_a = c.vertex_a;
                contact.vertex_b = c.vertex_b;
                contact.on_a = c.on_a;
                contact.on_b = c.on_b;
            }
        }
        contact.crossings = static_cast<std::uint32_t>(end - i);
        contact.point = sum / static_cast<float>(end - i);
        const float push_length = glm::length(push);
        contact.normal = push_length > 0.0f ? push / push_length : glm::vec3(0.0f);
        out.contacts.push_back(contact);
        i = end;
    }
    return ok_status();
}

Result<std::uint64_t> CollisionDetector::trace_bare(std::span<const float> positions,
                                                    BareRays rays) {
    Impl& d = *impl_;
    if (Status s = update_scene(positions); !s) return s.error();
    const std::uint64_t hits = d.trace_bare_rays(rays == BareRays::all_edges);
    if (Status s = d.take_device_error("tracing"); !s) return s.error();
    return hits;
}

std::uint64_t CollisionDetector::Impl::trace_bare_rays(bool all) {
    if (!geometry) return 0;
    const float* p = vertices.data();
    const std::size_t count =
        all ? edges.size() : std::min<std::uint64_t>(traced_count.load(), traced_rays.size());
    std::atomic<std::uint64_t> hits{0};
    // The last check's rays in small chunks (a few thousand rays, unevenly costly), as
    // retrace_last_check() traces them.
    for_chunks(count, all ? 512 : 32, [&](std::size_t first, std::size_t end, int) {
        std::uint64_t mine = 0;
        for (std::size_t i = first; i < end; ++i) {
            const std::size_t e = all ? i : traced_rays[i].edge;
            const auto [p0, dir, length] = edge_segment(p, edges[e]);
            if (!(length > 0.0f)) continue;
            RTCIntersectContext context;
            rtcInitIntersectContext(&context);
            RTCRayHit hit =
                edge_ray(p0, dir, length, all ? glm::vec2(0.0f, 1.0f) : traced_rays[i].span);
            rtcIntersect1(scene, &context, &hit);
            if (hit.hit.geomID != RTC_INVALID_GEOMETRY_ID) ++mine;
        }
        hits.fetch_add(mine, std::memory_order_relaxed);
    });
    return hits.load();
}

Result<std::uint64_t> CollisionDetector::retrace_last_check(bool bare) {
    Impl& d = *impl_;
    if (!d.geometry || d.tags.parent.size() < 2) return std::uint64_t{0};
    std::uint64_t found = 0;
    if (bare) {
        found = d.trace_bare_rays(false);
    } else {
        // The crossings land in the frame's buffer, after the last check() has reduced them.
        d.crossing_count.store(0, std::memory_order_relaxed);
        d.lost.store(0, std::memory_order_relaxed);
        const float* p = d.vertices.data();
        const std::size_t count =
            std::min<std::uint64_t>(d.traced_count.load(), d.traced_rays.size());
        d.for_chunks(count, 32, [&](std::size_t first, std::size_t end, int me) {
            Impl::RayOutput& mine = d.ray_outputs[static_cast<std::size_t>(me)];
            for (std::size_t i = first; i < end; ++i)
                d.trace(d.traced_rays[i].edge, d.traced_rays[i].span, p, mine, false);
            d.flush(mine);
        });
        found = d.crossing_count.load() + d.lost.load();
        d.crossing_count.store(0, std::memory_order_relaxed);
        d.lost.store(0, std::memory_order_relaxed);
    }
    if (Status s = d.take_device_error("tracing"); !s) return s.error();
    return found;
}

// --- Report ----------------------------------------------------------------------------------

CollisionReport::CollisionReport(std::size_t branch_count, bool include_leaves, bool response)
    : branch_count_(branch_count), include_leaves_(include_leaves), response_(response) {}

Status CollisionReport::add_frame(std::uint64_t index, double time, const FrameCollisions& frame) {
    if (!std::isfinite(time)) return error("collision report: frame ", index, " has time ", time);
    if (any_frame_ && index <= last_index_)
        return error("collision report: frame ", index, " after frame ", last_index_,
                     " (frames must come in order)");
    any_frame_ = true;
    last_index_ = index;
    ++frame_count_;
    if (frame.contacts.empty()) return ok_status();
    frames_.push_back({index, time, frame.truncated, frame.contacts});
    for (const BranchContact& c : frame.contacts) {
        auto at = std::lower_bound(
            pairs_.begin(), pairs_.end(), c, [](const PairSummary& s, const BranchContact& k) {
                return s.branch_a != k.branch_a ? s.branch_a < k.branch_a : s.branch_b < k.branch_b;
            });
        if (at == pairs_.end() || at->branch_a != c.branch_a || at->branch_b != c.branch_b) {
            PairSummary s;
            s.branch_a = c.branch_a;
            s.branch_b = c.branch_b;
            s.first_frame = index;
            s.first_time = time;
            s.max_depth = -1.0f;
            at = pairs_.insert(at, s);
        }
        ++at->frames;
        if (c.depth > at->max_depth) {
            at->max_depth = c.depth;
            at->max_depth_frame = index;
            at->max_depth_point = c.point;
        }
    }
    return ok_status();
}

std::vector<PairSummary> CollisionReport::worst_pairs() const {
    std::vector<PairSummary> pairs = pairs_;
    std::sort(pairs.begin(), pairs.end(), [](const PairSummary& x, const PairSummary& y) {
        if (x.max_depth != y.max_depth) return x.max_depth > y.max_depth;
        if (x.frames != y.frames) return x.frames > y.frames;
        if (x.branch_a != y.branch_a) return x.branch_a < y.branch_a;
        return x.branch_b < y.branch_b;
    });
    return pairs;
}

const PairSummary* CollisionReport::pair(std::uint32_t a, std::uint32_t b) const {
    if (a > b) std::swap(a, b);
    for (const PairSummary& s : pairs_)
        if (s.branch_a == a && s.branch_b == b) return &s;
    return nullptr;
}

namespace {

nlohmann::json vec3_json(glm::vec3 v) {
    return nlohmann::json::array({v.x, v.y, v.z});
}

}  // namespace

std::string collision_report_json(const CollisionReport& report) {
    using nlohmann::json;
    json root;
    root["format"] = "treecage-collisions";
    root["version"] = 1;
    root["branch_count"] = report.branch_count();
    root["include_leaves"] = report.include_leaves();
    root["response"] = report.response();
    root["frame_count"] = report.frame_count();
    root["frames_with_collisions"] = report.frames_with_collisions();
    json pairs = json::array();
    for (const PairSummary& s : report.worst_pairs())
        pairs.push_back({{"branch_a", s.branch_a},
                         {"branch_b", s.branch_b},
                         {"first_frame", s.first_frame},
                         {"first_time", s.first_time},
                         {"frames", s.frames},
                         {"max_depth", s.max_depth},
                         {"max_depth_frame", s.max_depth_frame},
                         {"max_depth_point", vec3_json(s.max_depth_point)}});
    root["pairs"] = std::move(pairs);
    json rest = json::array();
    for (const BranchContact& c : report.rest_contacts())
        rest.push_back({{"branch_a", c.branch_a},
                        {"branch_b", c.branch_b},
                        {"point", vec3_json(c.point)},
                        {"depth", c.depth}});
    root["rest_pairs"] = std::move(rest);
    json frames = json::array();
    for (const CollisionReport::Frame& f : report.frames()) {
        json contacts = json::array();
        for (const BranchContact& c : f.contacts)
            contacts.push_back({{"branch_a", c.branch_a},
                                {"branch_b", c.branch_b},
                                {"point", vec3_json(c.point)},
                                {"depth", c.depth},
                                {"normal", vec3_json(c.normal)},
                                {"crossings", c.crossings}});
        frames.push_back({{"frame", f.index},
                          {"time", f.time},
                          {"truncated", f.truncated},
                          {"contacts", std::move(contacts)}});
    }
    root["frames"] = std::move(frames);
    return root.dump(1);
}

Status write_collision_report(const CollisionReport& report, const std::string& path) {
    const std::string text = collision_report_json(report);
    return write_file_atomically(path, [&](std::ostream& out) -> Status {
        out << text << '\n';
        if (!out) return error(path, ": cannot write the collision report");
        return ok_status();
    });
}

// --- Response --------------------------------------------------------------------------------

Result<CollisionResponse> CollisionResponse::create(const Binding& binding,
                                                    std::span<const float> control_stiffness,
                                                    float strength, float hold_seconds) {
    if (control_stiffness.size() != binding.control_count())
        return error("collision response: ", control_stiffness.size(), " stiffnesses for ",
                     binding.control_count(), " cage vertices");
    if (!std::isfinite(strength) || strength < 0.0f)
        return error("collision response: strength = ", strength, " must be finite and ≥ 0");
    if (!std::isfinite(hold_seconds) || hold_seconds < 0.0f)
        return error("collision response: hold_seconds = ", hold_seconds,
                     " must be finite and ≥ 0");
    for (std::size_t k = 0; k < control_stiffness.size(); ++k)
        if (!std::isfinite(control_stiffness[k]) || control_stiffness[k] < 0.0f)
            return error("collision response: stiffness of cage vertex ", k, " is ",
                         control_stiffness[k]);
    CollisionResponse response;
    response.binding_ = &binding;
    response.stiffness_.assign(control_stiffness.begin(), control_stiffness.end());
    response.strength_ = strength;
    response.hold_seconds_ = hold_seconds;
    response.held_.assign(3 * binding.control_count(), 0.0f);
    response.fresh_.assign(3 * binding.control_count(), 0.0f);
    const std::size_t most = binding.max_weights_per_vertex();
    response.controls_.resize(most);
    response.weights_.resize(most);
    response.merged_controls_.resize(6 * most);
    response.merged_weights_.resize(6 * most);
    return response;
}

namespace {

constexpr float max_projection_stretch = 4.0f;

Status check_contacts(const FrameCollisions& frame, std::size_t vertex_count) {
    const auto bad_point = [&](const ContactPoint& point) {
        for (int corner = 0; corner < 3; ++corner)
            if (point.vertices[corner] >= vertex_count || !std::isfinite(point.weights[corner]))
                return true;
        return false;
    };
    for (const BranchContact& c : frame.contacts)
        if (c.vertex_a >= vertex_count || c.vertex_b >= vertex_count || !std::isfinite(c.depth) ||
            !std::isfinite(c.normal.x) || !std::isfinite(c.normal.y) ||
            !std::isfinite(c.normal.z) || bad_point(c.on_a) || bad_point(c.on_b))
            return error("collision response: contact of branches ", c.branch_a, " and ",
                         c.branch_b, " has a vertex out of range or a non-finite value");
    return ok_status();
}

}  // namespace

Result<std::size_t> CollisionResponse::project(const FrameCollisions& frame,
                                               std::span<const float> inverse_mass, float margin,
                                               std::span<float> controls,
                                               std::span<float> velocities) {
    const std::size_t control_count = binding_->control_count();
    if (inverse_mass.size() != control_count || controls.size() != 3 * control_count ||
        velocities.size() != 3 * control_count)
        return error("collision response: project needs ", control_count, " inverse masses and ",
                     3 * control_count, " floats of controls and of velocities (got ",
                     inverse_mass.size(), ", ", controls.size(), ", ", velocities.size(), ")");
    if (!std::isfinite(margin) || margin < 0.0f)
        return error("collision response: separation margin ", margin, " must be finite and ≥ 0");
    if (Status s = check_contacts(frame, binding_->vertex_count()); !s) return s.error();
    std::size_t applied = 0;
    for (const BranchContact& c : frame.contacts) {
        const float normal_length = glm::length(c.normal);
        if (!(normal_length > 0.5f)) continue;  // no direction to push along
        const glm::vec3 n = c.normal / normal_length;
        // g = W(on_a) − W(on_b) over the union of the points' vertices' controls.
        std::size_t count = 0;
        const auto add = [&](const ContactPoint& point, float sign) {
            for (int corner = 0; corner < 3; ++corner) {
                const float share = sign * point.weights[corner];
                if (share == 0.0f) continue;
                const std::size_t entries =
                    binding_->vertex_weights(point.vertices[corner], controls_, weights_);
                for (std::size_t i = 0; i < entries; ++i) {
                    std::size_t j = 0;
                    while (j < count && merged_controls_[j] != controls_[i])
                        ++j;
                    if (j == count) {
                        merged_controls_[count] = controls_[i];
                        merged_weights_[count++] = 0.0f;
                    }
                    merged_weights_[j] += share * weights_[i];
                }
            }
        };
        add(c.on_a, 1.0f);
        add(c.on_b, -1.0f);
        float metric = 0.0f, approach = 0.0f, largest = 0.0f;
        for (std::size_t j = 0; j < count; ++j) {
            const std::uint32_t k = merged_controls_[j];
            const float g = merged_weights_[j];
            metric += inverse_mass[k] * g * g;
            largest = std::max(largest, inverse_mass[k] * std::abs(g));
            approach += g * glm::dot(load3(&velocities[3 * std::size_t{k}]), n);
        }
        if (!(metric > 0.0f) || !(largest > 0.0f)) continue;
        // No control moves by more than max_projection_stretch × the separation: a pair that
        // the controls can barely pull apart is pushed part of the way (the next pass goes on).
        const float separation = c.depth + margin;
        const float lambda =
            std::min(separation / metric, max_projection_stretch * separation / largest);
        const float mu = approach < 0.0f ? std::min(-approach / metric,
                                                    max_projection_stretch * -approach / largest)
                                         : 0.0f;
        for (std::size_t j = 0; j < count; ++j) {
            const std::size_t k = merged_controls_[j];
            const float scale = inverse_mass[k] * merged_weights_[j];
            for (int axis = 0; axis < 3; ++axis) {
                controls[3 * k + axis] += scale * lambda * n[axis];
                velocities[3 * k + axis] += scale * mu * n[axis];
            }
        }
        ++applied;
    }
    return applied;
}

void CollisionResponse::reset() {
    std::fill(held_.begin(), held_.end(), 0.0f);
}

Status CollisionResponse::forces(const FrameCollisions& frame, double seconds,
                                 std::span<float> force) {
    if (force.size() != held_.size())
        return error("collision response: ", force.size(), " force floats for ", held_.size() / 3,
                     " cage vertices (", held_.size(), " expected)");
    if (!std::isfinite(seconds) || seconds < 0.0)
        return error("collision response: a frame of ", seconds, " s");
    if (Status s = check_contacts(frame, binding_->vertex_count()); !s) return s;
    const float fade =
        hold_seconds_ > 0.0f ? static_cast<float>(std::exp(-seconds / hold_seconds_)) : 0.0f;
    std::fill(fresh_.begin(), fresh_.end(), 0.0f);
    for (const BranchContact& c : frame.contacts) {
        const glm::vec3 push = strength_ * c.depth * c.normal;
        const std::uint32_t vertices[2] = {c.vertex_a, c.vertex_b};
        const float signs[2] = {1.0f, -1.0f};
        for (int side = 0; side < 2; ++side) {
            const std::size_t n = binding_->vertex_weights(vertices[side], controls_, weights_);
            for (std::size_t j = 0; j < n; ++j) {
                const std::size_t k = controls_[j];
                const float scale = signs[side] * stiffness_[k] * weights_[j];
                fresh_[3 * k] += scale * push.x;
                fresh_[3 * k + 1] += scale * push.y;
                fresh_[3 * k + 2] += scale * push.z;
            }
        }
    }
    // Per control, the fresh push where it is stronger than the faded one: a pair still in
    // contact is pushed as hard as its depth says, not harder every frame (no wind-up).
    for (std::size_t k = 0; 3 * k < held_.size(); ++k) {
        const glm::vec3 faded = fade * load3(&held_[3 * k]), now = load3(&fresh_[3 * k]);
        const glm::vec3 f = glm::dot(now, now) > glm::dot(faded, faded) ? now : faded;
        held_[3 * k] = f.x;
        held_[3 * k + 1] = f.y;
        held_[3 * k + 2] = f.z;
    }
    std::copy(held_.begin(), held_.end(), force.begin());
    return ok_status();
}

}  // namespace treecage
