#include "treecage/engine/collisions.hpp"

#include <embree3/rtcore.h>
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <sstream>

#include <glm/geometric.hpp>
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
RTCRayHit edge_ray(glm::vec3 p0, glm::vec3 dir, float length) {
    RTCRayHit hit;
    hit.ray.org_x = p0.x;
    hit.ray.org_y = p0.y;
    hit.ray.org_z = p0.z;
    hit.ray.dir_x = dir.x;
    hit.ray.dir_y = dir.y;
    hit.ray.dir_z = dir.z;
    hit.ray.tnear = edge_margin * length;
    hit.ray.tfar = (1.0f - edge_margin) * length;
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

    ~Impl() {
        if (geometry) rtcReleaseGeometry(geometry);
        if (scene) rtcReleaseScene(scene);
        if (device) rtcReleaseDevice(device);
    }

    Status take_device_error(const char* what) { return errors.take(what); }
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

// Intersection filter: records each hit on another branch's surface that is not a junction, and
// rejects every hit so the traversal goes on to the next one (all crossings, not the closest).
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
        if (ray->count < max_hits_per_ray) {
            ray->t[ray->count] = t;
            ray->triangle[ray->count] = triangle;
            ray->u[ray->count] = RTCHitN_u(args->hit, args->N, i);
            ray->v[ray->count] = RTCHitN_v(args->hit, args->N, i);
            ++ray->count;
        } else {
            ++ray->overflow;
        }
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

    // The device, its error callback, and the dynamic scene.
    const std::string config = options.threads > 0 ? "threads=" + std::to_string(d.threads) : "";
    d.device = rtcNewDevice(config.c_str());
    if (!d.device)
        return error("collisions: cannot create an Embree device (error ",
                     static_cast<int>(rtcGetDeviceError(nullptr)), ")");
    rtcSetDeviceErrorFunction(d.device, device_error_callback, &d.errors);
    d.scene = rtcNewScene(d.device);
    rtcSetSceneFlags(d.scene, RTC_SCENE_FLAG_DYNAMIC | RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION);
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

Status CollisionDetector::update_scene(std::span<const float> positions) {
    Impl& d = *impl_;
    if (positions.size() != 3 * d.vertex_count)
        return error("collisions: ", positions.size(), " position floats for ", d.vertex_count,
                     " vertices (", 3 * d.vertex_count, " expected)");
    for (std::size_t i = 0; i < positions.size(); ++i)
        if (!std::isfinite(positions[i]))
            return error("collisions: vertex ", i / 3, " has a NaN or infinite position");
    std::copy(positions.begin(), positions.end(), d.vertices.begin());
    if (d.geometry) {
        rtcUpdateGeometryBuffer(d.geometry, RTC_BUFFER_TYPE_VERTEX, 0);
        rtcCommitGeometry(d.geometry);
    }
    rtcCommitScene(d.scene);
    return d.take_device_error("updating the scene");
}

Status CollisionDetector::check(std::span<const float> positions, FrameCollisions& out) {
    Impl& d = *impl_;
    out.contacts.clear();
    out.rays = 0;
    out.crossings = 0;
    out.truncated = false;
    if (Status s = update_scene(positions); !s) return s;
    if (d.tags.parent.size() < 2 || !d.geometry) return ok_status();

    d.crossing_count.store(0, std::memory_order_relaxed);
    const float* p = d.vertices.data();
    const auto edge_count = static_cast<std::int64_t>(d.edges.size());
    std::atomic<std::uint64_t> lost{0};
#pragma omp parallel for schedule(dynamic, 512) num_threads(d.threads) if (d.threads > 1)
    for (std::int64_t e = 0; e < edge_count; ++e) {
        const Edge& edge = d.edges[static_cast<std::size_t>(e)];
        const auto [p0, dir, length] = edge_segment(p, edge);
        if (!(length > 0.0f)) continue;
        RayContext ray;
        rtcInitIntersectContext(&ray.base);
        ray.base.filter = collect_crossings;
        ray.tags = &d.tags;
        ray.branch = edge.branch;
        ray.rest0 = load3(d.rest.data() + 3 * std::size_t{edge.v0});
        ray.rest1 = load3(d.rest.data() + 3 * std::size_t{edge.v1});
        ray.length = length;
        RTCRayHit hit = edge_ray(p0, dir, length);
        rtcIntersect1(d.scene, &ray.base, &hit);
        if (ray.overflow) lost.fetch_add(ray.overflow, std::memory_order_relaxed);
        if (ray.count == 0) continue;

        // In order along the edge, then each crossing's depth from the stretch inside.
        for (std::uint32_t i = 1; i < ray.count; ++i)
            for (std::uint32_t j = i; j > 0 && ray.t[j] < ray.t[j - 1]; --j) {
                std::swap(ray.t[j], ray.t[j - 1]);
                std::swap(ray.triangle[j], ray.triangle[j - 1]);
                std::swap(ray.u[j], ray.u[j - 1]);
                std::swap(ray.v[j], ray.v[j - 1]);
            }
        glm::vec3 normal[max_hits_per_ray];
        bool entering[max_hits_per_ray];
        for (std::uint32_t i = 0; i < ray.count; ++i) {
            const std::uint32_t* tri = d.indices.data() + 3 * std::size_t{ray.triangle[i]};
            const glm::vec3 a = load3(p + 3 * std::size_t{tri[0]});
            const glm::vec3 n = glm::cross(load3(p + 3 * std::size_t{tri[1]}) - a,
                                           load3(p + 3 * std::size_t{tri[2]}) - a);
            const float n_length = glm::length(n);
            normal[i] = n_length > 0.0f ? n / n_length : glm::vec3(0.0f);
            entering[i] = glm::dot(dir, normal[i]) < 0.0f;
        }
        for (std::uint32_t i = 0; i < ray.count; ++i) {
            const std::uint32_t other = d.tags.triangle_branch[ray.triangle[i]];
            float inside = entering[i] ? length - ray.t[i] : ray.t[i];
            if (entering[i]) {
                for (std::uint32_t j = i + 1; j < ray.count; ++j)
                    if (d.tags.triangle_branch[ray.triangle[j]] == other && !entering[j]) {
                        inside = 0.5f * (ray.t[j] - ray.t[i]);
                        break;
                    }
            } else {
                for (std::uint32_t j = i; j-- > 0;)
                    if (d.tags.triangle_branch[ray.triangle[j]] == other && entering[j]) {
                        inside = 0.5f * (ray.t[i] - ray.t[j]);
                        break;
                    }
            }
            Crossing c;
            c.edge = static_cast<std::uint32_t>(e);
            c.triangle = ray.triangle[i];
            c.t = ray.t[i];
            c.point = p0 + ray.t[i] * dir;
            // No point of a branch is deeper below its surface than its radius: this bounds
            // the estimate where an exit was missed (a twisted, strongly deformed stretch).
            c.depth =
                std::min(inside * std::abs(glm::dot(dir, normal[i])), d.tags.max_radius[other]);
            const std::uint32_t inside_vertex = entering[i] ? edge.v1 : edge.v0;
            const std::uint32_t* tri = d.indices.data() + 3 * std::size_t{ray.triangle[i]};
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
            const std::uint64_t slot = d.crossing_count.fetch_add(1, std::memory_order_relaxed);
            if (slot < d.crossings.size()) d.crossings[slot] = c;
        }
    }
    if (Status s = d.take_device_error("tracing"); !s) return s;

    const std::uint64_t found = d.crossing_count.load() + lost.load();
    const std::size_t kept = static_cast<std::size_t>(
        std::min<std::uint64_t>(d.crossing_count.load(), d.crossings.size()));
    out.rays = d.edges.size();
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

Result<std::uint64_t> CollisionDetector::trace_bare(std::span<const float> positions) {
    Impl& d = *impl_;
    if (Status s = update_scene(positions); !s) return s.error();
    if (!d.geometry) return std::uint64_t{0};
    const float* p = d.vertices.data();
    const auto edge_count = static_cast<std::int64_t>(d.edges.size());
    std::uint64_t hits = 0;
#pragma omp parallel for schedule(dynamic, 512) num_threads(d.threads) if (d.threads > 1) \
    reduction(+ : hits)
    for (std::int64_t e = 0; e < edge_count; ++e) {
        const auto [p0, dir, length] = edge_segment(p, d.edges[static_cast<std::size_t>(e)]);
        if (!(length > 0.0f)) continue;
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        RTCRayHit hit = edge_ray(p0, dir, length);
        rtcIntersect1(d.scene, &context, &hit);
        if (hit.hit.geomID != RTC_INVALID_GEOMETRY_ID) ++hits;
    }
    if (Status s = d.take_device_error("tracing"); !s) return s.error();
    return hits;
}

// --- Report -------------------------------------------------------------------------------------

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

// --- Response -----------------------------------------------------------------------------------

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
