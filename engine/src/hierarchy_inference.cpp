#include "treecage/engine/hierarchy_inference.hpp"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numeric>
#include <queue>
#include <sstream>
#include <tuple>
#include <unordered_map>

#include <glm/common.hpp>
#include <glm/geometric.hpp>

namespace treecage {
namespace {

template <class... Parts>
std::string text(const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    return out.str();
}

bool finite(const glm::vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

// ---------------------------------------------------------------------------------------------
// Union-find with path halving and union by size.
class DisjointSets {
public:
    explicit DisjointSets(std::size_t count) : parent_(count), size_(count, 1) {
        std::iota(parent_.begin(), parent_.end(), 0u);
    }
    std::uint32_t find(std::uint32_t x) {
        while (parent_[x] != x) {
            parent_[x] = parent_[parent_[x]];
            x = parent_[x];
        }
        return x;
    }
    /// True when a and b were in different sets.
    bool unite(std::uint32_t a, std::uint32_t b) {
        a = find(a);
        b = find(b);
        if (a == b) return false;
        if (size_[a] < size_[b]) std::swap(a, b);
        parent_[b] = a;
        size_[a] += size_[b];
        return true;
    }

private:
    std::vector<std::uint32_t> parent_;
    std::vector<std::uint32_t> size_;
};

// ---------------------------------------------------------------------------------------------
// Eigen decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations (double precision).
struct SymmetricEigen {
    std::array<double, 3> values{};                  // descending
    std::array<std::array<double, 3>, 3> vectors{};  // vectors[k] belongs to values[k]
};

SymmetricEigen symmetric_eigen(std::array<std::array<double, 3>, 3> a) {
    std::array<std::array<double, 3>, 3> v{};
    for (int i = 0; i < 3; ++i)
        v[i][i] = 1.0;
    for (int sweep = 0; sweep < 50; ++sweep) {
        const double off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        const double diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        if (off <= 1e-30 * diag || off == 0.0) break;
        for (int p = 0; p < 2; ++p)
            for (int q = p + 1; q < 3; ++q) {
                if (a[p][q] == 0.0) continue;
                const double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                const double t = (theta >= 0.0 ? 1.0 : -1.0) /
                                 (std::abs(theta) + std::sqrt(theta * theta + 1.0));
                const double c = 1.0 / std::sqrt(t * t + 1.0);
                const double s = t * c;
                for (int k = 0; k < 3; ++k) {
                    const double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) {
                    const double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; ++k) {
                    const double vkp = v[k][p], vkq = v[k][q];
                    v[k][p] = c * vkp - s * vkq;
                    v[k][q] = s * vkp + c * vkq;
                }
            }
    }
    std::array<int, 3> order = {0, 1, 2};
    std::sort(order.begin(), order.end(), [&](int i, int j) { return a[i][i] > a[j][j]; });
    SymmetricEigen result;
    for (int k = 0; k < 3; ++k) {
        result.values[k] = a[order[k]][order[k]];
        for (int r = 0; r < 3; ++r)
            result.vectors[k][r] = v[r][order[k]];
    }
    return result;
}

// ---------------------------------------------------------------------------------------------
// Closest point on a polyline, by arc length.
struct PolylineProjection {
    float distance = 0.0f;
    float arc = 0.0f;  // arc length from the first point
};

PolylineProjection project_onto_polyline(std::span<const glm::vec3> line, glm::vec3 p) {
    PolylineProjection best{glm::distance(p, line.front()), 0.0f};
    float walked = 0.0f;
    for (std::size_t i = 1; i < line.size(); ++i) {
        const glm::vec3 ab = line[i] - line[i - 1];
        const float length2 = glm::dot(ab, ab);
        const float u =
            length2 > 0.0f ? std::clamp(glm::dot(p - line[i - 1], ab) / length2, 0.0f, 1.0f) : 0.0f;
        const float d = glm::distance(p, line[i - 1] + u * ab);
        const float length = std::sqrt(length2);
        if (d < best.distance) best = {d, walked + u * length};
        walked += length;
    }
    return best;
}

float polyline_length(std::span<const glm::vec3> line) {
    float length = 0.0f;
    for (std::size_t i = 1; i < line.size(); ++i)
        length += glm::distance(line[i - 1], line[i]);
    return length;
}

// ---------------------------------------------------------------------------------------------
// Uniform grid over skeleton segments (swept tubes) for "which branches are near this point".
struct TubeSegment {
    std::uint32_t branch;
    glm::vec3 a, b;
    float radius_a, radius_b;
    float arc_start, arc_length, branch_length;
};

struct TubeHit {
    float axis_distance;
    float radius;
    float parameter;  // arc fraction along the branch
    float gap() const { return axis_distance - radius; }
};

TubeHit tube_distance(const TubeSegment& s, glm::vec3 p) {
    const glm::vec3 ab = s.b - s.a;
    const float length2 = glm::dot(ab, ab);
    const float u = length2 > 0.0f ? std::clamp(glm::dot(p - s.a, ab) / length2, 0.0f, 1.0f) : 0.0f;
    const float radius = s.radius_a + u * (s.radius_b - s.radius_a);
    const float parameter =
        s.branch_length > 0.0f ? (s.arc_start + u * s.arc_length) / s.branch_length : 0.0f;
    return {glm::distance(p, s.a + u * ab), radius, std::clamp(parameter, 0.0f, 1.0f)};
}

class TubeGrid {
public:
    /// skeletons[b] = polyline of branch b (at least one point each).
    explicit TubeGrid(const std::vector<std::vector<SkeletonPoint>>& skeletons) {
        for (std::uint32_t b = 0; b < skeletons.size(); ++b) {
            const auto& skeleton = skeletons[b];
            const float length = skeleton_length(skeleton);
            float arc = 0.0f;
            if (skeleton.size() == 1)
                segments_.push_back({b, skeleton[0].position, skeleton[0].position,
                                     skeleton[0].radius, skeleton[0].radius, 0.0f, 0.0f, 0.0f});
            for (std::size_t i = 1; i < skeleton.size(); ++i) {
                const float segment = glm::distance(skeleton[i - 1].position, skeleton[i].position);
                segments_.push_back({b, skeleton[i - 1].position, skeleton[i].position,
                                     skeleton[i - 1].radius, skeleton[i].radius, arc, segment,
                                     length});
                arc += segment;
            }
        }
        if (segments_.empty()) return;
        lower_ = glm::vec3(std::numeric_limits<float>::max());
        upper_ = glm::vec3(std::numeric_limits<float>::lowest());
        std::vector<float> lengths;
        for (const TubeSegment& s : segments_) {
            const float r = std::max(s.radius_a, s.radius_b);
            lower_ = glm::min(lower_, glm::min(s.a, s.b) - r);
            upper_ = glm::max(upper_, glm::max(s.a, s.b) + r);
            lengths.push_back(s.arc_length + 2.0f * r);
        }
        std::nth_element(lengths.begin(), lengths.begin() + lengths.size() / 2, lengths.end());
        const glm::vec3 extent = upper_ - lower_;
        const float largest = std::max({extent.x, extent.y, extent.z, 1e-12f});
        cell_ = std::max(lengths[lengths.size() / 2], largest / 64.0f);
        if (!(std::isfinite(extent.x) && std::isfinite(extent.y) && std::isfinite(extent.z) &&
              std::isfinite(cell_) && cell_ > 0.0f)) {
            // Non-finite bounds (NaN or overflowing radii from a file): one cell, every query
            // visits every segment once.
            lower_ = glm::vec3(0.0f);
            upper_ = glm::vec3(0.0f);
            cell_ = 1.0f;
        }
        for (int k = 0; k < 3; ++k) {
            const float cells = (upper_[k] - lower_[k]) / cell_;
            dims_[k] = cells >= 0.0f && cells < 63.0f ? static_cast<int>(cells) + 1 : 64;
        }
        // Two passes: count the segments per cell, then fill (compressed rows).
        const std::size_t cell_count = static_cast<std::size_t>(dims_[0]) * dims_[1] * dims_[2];
        offsets_.assign(cell_count + 1, 0);
        for (int pass = 0; pass < 2; ++pass) {
            std::vector<std::uint32_t> cursor;
            if (pass == 1) {
                for (std::size_t c = 0; c < cell_count; ++c)
                    offsets_[c + 1] += offsets_[c];
                cursor.assign(offsets_.begin(), offsets_.end() - 1);
                entries_.resize(offsets_.back());
            }
            for (std::uint32_t i = 0; i < segments_.size(); ++i) {
                const TubeSegment& s = segments_[i];
                const float r = std::max(s.radius_a, s.radius_b);
                const std::array<int, 3> lo = cell_of(glm::min(s.a, s.b) - r);
                const std::array<int, 3> hi = cell_of(glm::max(s.a, s.b) + r);
                // A tube over many cells (a huge radius) is visited by every query instead.
                if (std::size_t(hi[0] - lo[0] + 1) * std::size_t(hi[1] - lo[1] + 1) *
                        std::size_t(hi[2] - lo[2] + 1) >
                    max_cells_per_segment) {
                    if (pass == 0) large_.push_back(i);
                    continue;
                }
                for (int x = lo[0]; x <= hi[0]; ++x)
                    for (int y = lo[1]; y <= hi[1]; ++y)
                        for (int z = lo[2]; z <= hi[2]; ++z) {
                            const std::size_t c = cell_index(x, y, z);
                            if (pass == 0)
                                ++offsets_[c + 1];
                            else
                                entries_[cursor[c]++] = i;
                        }
            }
        }
        stamp_.assign(segments_.size(), 0);
    }

    /// Calls visit(segment, hit) for every segment whose tube could come within `reach` of p
    /// (and some farther ones): every segment with gap ≤ reach is visited once.
    template <class Visit>
    void visit_near(glm::vec3 p, float reach, Visit&& visit) {
        visit_cells(p, cell_of(p - reach), cell_of(p + reach), visit);
    }

    /// The segment minimising score(hit) where score(hit) ≥ hit.gap() (so the search can stop
    /// once the best score is within the searched reach). Skips segments of `skip` branches.
    /// Null for a point that is not finite, or when every segment is skipped.
    template <class Score, class Skip>
    std::pair<const TubeSegment*, TubeHit> nearest(glm::vec3 p, Score&& score, Skip&& skip) {
        const TubeSegment* best = nullptr;
        TubeHit best_hit{};
        if (!(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)))
            return {best, best_hit};
        float best_score = std::numeric_limits<float>::max();
        const std::array<int, 3> last = {dims_[0] - 1, dims_[1] - 1, dims_[2] - 1};
        for (float reach = cell_ * 0.5f;; reach *= 2.0f) {
            const std::array<int, 3> lo = cell_of(p - reach), hi = cell_of(p + reach);
            visit_cells(p, lo, hi, [&](const TubeSegment& s, const TubeHit& hit) {
                if (skip(s.branch)) return;
                const float value = score(hit);
                if (value < best_score) {
                    best_score = value;
                    best = &s;
                    best_hit = hit;
                }
            });
            if (best && best_score <= reach) break;
            // Every cell searched (the reach grows to infinity at worst): nothing nearer.
            if ((lo == std::array<int, 3>{0, 0, 0} && hi == last) ||
                !(reach < std::numeric_limits<float>::max()))
                break;
        }
        return {best, best_hit};
    }

private:
    // A segment over more cells than this goes to large_ (visited by every query).
    static constexpr std::size_t max_cells_per_segment = 4096;

    template <class Visit>
    void visit_cells(glm::vec3 p, std::array<int, 3> lo, std::array<int, 3> hi, Visit&& visit) {
        if (segments_.empty()) return;
        ++current_stamp_;
        for (const std::uint32_t i : large_) {
            stamp_[i] = current_stamp_;
            visit(segments_[i], tube_distance(segments_[i], p));
        }
        for (int x = lo[0]; x <= hi[0]; ++x)
            for (int y = lo[1]; y <= hi[1]; ++y)
                for (int z = lo[2]; z <= hi[2]; ++z) {
                    const std::size_t c = cell_index(x, y, z);
                    for (std::uint32_t e = offsets_[c]; e < offsets_[c + 1]; ++e) {
                        const std::uint32_t i = entries_[e];
                        if (stamp_[i] == current_stamp_) continue;
                        stamp_[i] = current_stamp_;
                        visit(segments_[i], tube_distance(segments_[i], p));
                    }
                }
    }

    std::array<int, 3> cell_of(glm::vec3 p) const {
        std::array<int, 3> c{};
        for (int k = 0; k < 3; ++k) {
            // NaN and below the grid → the first cell, above (+∞ included) → the last.
            const float f = std::floor((p[k] - lower_[k]) / cell_);
            c[k] = f >= 0.0f ? static_cast<int>(std::min(f, static_cast<float>(dims_[k] - 1))) : 0;
        }
        return c;
    }
    std::size_t cell_index(int x, int y, int z) const {
        return (static_cast<std::size_t>(z) * dims_[1] + y) * dims_[0] + x;
    }

    std::vector<TubeSegment> segments_;
    glm::vec3 lower_{0.0f};
    glm::vec3 upper_{0.0f};
    float cell_ = 1.0f;
    std::array<int, 3> dims_ = {1, 1, 1};
    std::vector<std::uint32_t> offsets_;
    std::vector<std::uint32_t> entries_;
    std::vector<std::uint32_t> large_;  // segments over more than max_cells_per_segment cells
    std::vector<std::uint32_t> stamp_;
    std::uint32_t current_stamp_ = 0;
};

// Replaces `along` (arc fraction per vertex of `vertices`, from the straight axis) by the
// distance over the surface from the far end, found by two Dijkstra sweeps over the edges of
// `triangles` (plus zero-length links between vertices at the same position: seams). Returns
// that surface length, or 0 and leaves `along` alone when the triangles do not connect every
// vertex.
float surface_arc(std::span<const glm::vec3> positions, std::span<const std::uint32_t> triangles,
                  std::span<const std::uint32_t> vertices, std::vector<float>& along) {
    const std::size_t n = vertices.size();
    if (triangles.empty() || n < 2) return 0.0f;
    std::unordered_map<std::uint32_t, std::uint32_t> local;
    local.reserve(n);
    for (std::uint32_t i = 0; i < n; ++i)
        local.emplace(vertices[i], i);
    std::vector<std::pair<std::uint32_t, std::uint32_t>> edges;
    edges.reserve(triangles.size() * 2);
    for (std::size_t t = 0; t + 2 < triangles.size(); t += 3)
        for (int k = 0; k < 3; ++k) {
            auto a = local.find(triangles[t + k]), b = local.find(triangles[t + (k + 1) % 3]);
            if (a == local.end() || b == local.end()) continue;
            edges.emplace_back(a->second, b->second);
            edges.emplace_back(b->second, a->second);
        }
    std::vector<std::uint32_t> by_position(n);
    std::iota(by_position.begin(), by_position.end(), 0u);
    auto position_less = [&](std::uint32_t a, std::uint32_t b) {
        const glm::vec3 p = positions[vertices[a]], q = positions[vertices[b]];
        return std::tie(p.x, p.y, p.z) < std::tie(q.x, q.y, q.z);
    };
    std::sort(by_position.begin(), by_position.end(), position_less);
    for (std::size_t i = 1; i < n; ++i)
        if (positions[vertices[by_position[i]]] == positions[vertices[by_position[i - 1]]]) {
            edges.emplace_back(by_position[i], by_position[i - 1]);
            edges.emplace_back(by_position[i - 1], by_position[i]);
        }
    std::sort(edges.begin(), edges.end());
    edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
    std::vector<std::uint32_t> offsets(n + 1, 0);
    for (const auto& e : edges)
        ++offsets[e.first + 1];
    for (std::size_t i = 0; i < n; ++i)
        offsets[i + 1] += offsets[i];

    auto sweep = [&](std::uint32_t source) {
        std::vector<float> distance(n, std::numeric_limits<float>::infinity());
        using Entry = std::pair<float, std::uint32_t>;
        std::priority_queue<Entry, std::vector<Entry>, std::greater<>> queue;
        distance[source] = 0.0f;
        queue.emplace(0.0f, source);
        while (!queue.empty()) {
            const auto [d, at] = queue.top();
            queue.pop();
            if (d > distance[at]) continue;
            for (std::uint32_t e = offsets[at]; e < offsets[at + 1]; ++e) {
                const std::uint32_t to = edges[e].second;
                const float next =
                    d + glm::distance(positions[vertices[at]], positions[vertices[to]]);
                if (next < distance[to]) {
                    distance[to] = next;
                    queue.emplace(next, to);
                }
            }
        }
        return distance;
    };
    const auto start =
        static_cast<std::uint32_t>(std::min_element(along.begin(), along.end()) - along.begin());
    const std::vector<float> first = sweep(start);
    if (std::any_of(first.begin(), first.end(), [](float d) { return std::isinf(d); })) return 0.0f;
    const auto far_end =
        static_cast<std::uint32_t>(std::max_element(first.begin(), first.end()) - first.begin());
    const std::vector<float> second = sweep(far_end);
    const float length = *std::max_element(second.begin(), second.end());
    if (!(length > 0.0f)) return 0.0f;
    for (std::size_t i = 0; i < n; ++i)
        along[i] = second[i] / length;
    return length;
}

std::vector<std::vector<SkeletonPoint>> skeletons_of(std::span<const Branch> branches) {
    std::vector<std::vector<SkeletonPoint>> skeletons;
    skeletons.reserve(branches.size());
    for (const Branch& b : branches)
        skeletons.push_back(b.skeleton);
    return skeletons;
}

}  // namespace

// -------------------------------------------------------------------------------------------------

Status check_imported_mesh(const ImportedMesh& mesh, const std::string& where) {
    const std::size_t count = mesh.positions.size();
    if (count == 0 || mesh.indices.empty())
        return Error{where + ": the mesh is empty (no triangles)"};
    if (mesh.indices.size() % 3 != 0)
        return Error{text(where, ": index count ", mesh.indices.size(), " is not a multiple of 3")};
    if (mesh.normals.size() != count || mesh.uvs.size() != count ||
        mesh.materials.size() != count || (!mesh.groups.empty() && mesh.groups.size() != count))
        return Error{text(where, ": per-vertex arrays disagree with the ", count, " positions")};
    for (std::size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= count)
            return Error{text(where, ": triangle ", i / 3, " uses vertex ", mesh.indices[i],
                              ", out of range (", count, " vertices)")};
    for (std::size_t v = 0; v < count; ++v) {
        if (!finite(mesh.positions[v]))
            return Error{text(where, ": vertex ", v, " has a NaN or infinite coordinate")};
        if (!finite(mesh.normals[v]))
            return Error{text(where, ": normal of vertex ", v, " is NaN or infinite")};
        if (!std::isfinite(mesh.uvs[v].x) || !std::isfinite(mesh.uvs[v].y))
            return Error{text(where, ": uv of vertex ", v, " is NaN or infinite")};
    }
    for (std::uint32_t g : mesh.groups)
        if (g >= mesh.group_names.size())
            return Error{text(where, ": group index ", g, " out of range")};
    return ok_status();
}

MeshComponents connected_components(std::span<const glm::vec3> positions,
                                    std::span<const std::uint32_t> indices, float weld_tolerance) {
    const std::size_t count = positions.size();
    DisjointSets sets(count);
    for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
        assert(indices[t] < count && indices[t + 1] < count && indices[t + 2] < count);
        sets.unite(indices[t], indices[t + 1]);
        sets.unite(indices[t], indices[t + 2]);
    }
    MeshComponents result;
    // Weld by position: hash each vertex into a grid of cells one tolerance wide and compare
    // with the vertices already in the 27 cells around it.
    const float cell = weld_tolerance > 0.0f ? weld_tolerance : 1.0f;
    auto key_of = [&](std::int64_t x, std::int64_t y, std::int64_t z) {
        return static_cast<std::uint64_t>(x) * 0x9E3779B97F4A7C15ull ^
               static_cast<std::uint64_t>(y) * 0xC2B2AE3D27D4EB4Full ^
               static_cast<std::uint64_t>(z) * 0x165667B19E3779F9ull;
    };
    std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> cells;
    cells.reserve(count);
    const float tolerance2 = weld_tolerance * weld_tolerance;
    for (std::uint32_t v = 0; v < count; ++v) {
        const glm::vec3 p = positions[v];
        std::array<std::int64_t, 3> c{};
        for (int k = 0; k < 3; ++k)
            // Clamped before the conversion: coordinates of 1e36 with a tiny cell overflow int64.
            c[k] = weld_tolerance > 0.0f ? static_cast<std::int64_t>(std::clamp(
                                               std::floor(p[k] / cell), -4.0e18f, 4.0e18f))
                                         : 0;
        if (weld_tolerance > 0.0f) {
            for (std::int64_t dx = -1; dx <= 1; ++dx)
                for (std::int64_t dy = -1; dy <= 1; ++dy)
                    for (std::int64_t dz = -1; dz <= 1; ++dz) {
                        auto found = cells.find(key_of(c[0] + dx, c[1] + dy, c[2] + dz));
                        if (found == cells.end()) continue;
                        for (std::uint32_t other : found->second) {
                            const glm::vec3 d = positions[other] - p;
                            if (glm::dot(d, d) <= tolerance2 && sets.unite(other, v))
                                ++result.welded_vertices;
                        }
                    }
            cells[key_of(c[0], c[1], c[2])].push_back(v);
        } else {
            // Exact equality only: key on the bits of the position.
            std::uint32_t bits[3];
            std::memcpy(bits, &p, sizeof bits);
            auto& bucket = cells[key_of(bits[0], bits[1], bits[2])];
            for (std::uint32_t other : bucket)
                if (positions[other] == p && sets.unite(other, v)) ++result.welded_vertices;
            bucket.push_back(v);
        }
    }
    result.component_of_vertex.resize(count);
    std::vector<std::uint32_t> label(count, std::numeric_limits<std::uint32_t>::max());
    for (std::uint32_t v = 0; v < count; ++v) {
        const std::uint32_t root = sets.find(v);
        if (label[root] == std::numeric_limits<std::uint32_t>::max()) label[root] = result.count++;
        result.component_of_vertex[v] = label[root];
    }
    return result;
}

std::vector<SkeletonPoint> fit_skeleton(std::span<const glm::vec3> positions,
                                        std::span<const glm::vec3> normals,
                                        std::span<const std::uint32_t> triangles,
                                        std::span<const std::uint32_t> vertices) {
    assert(!vertices.empty() && normals.size() == positions.size());
    const std::size_t n = vertices.size();
    glm::dvec3 centroid(0.0);
    for (std::uint32_t v : vertices)
        centroid += glm::dvec3(positions[v]);
    centroid /= static_cast<double>(n);
    std::array<std::array<double, 3>, 3> covariance{};
    for (std::uint32_t v : vertices) {
        const glm::dvec3 d = glm::dvec3(positions[v]) - centroid;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                covariance[i][j] += d[i] * d[j];
    }
    const SymmetricEigen eigen = symmetric_eigen(covariance);
    const glm::vec3 axis =
        glm::vec3(static_cast<float>(eigen.vectors[0][0]), static_cast<float>(eigen.vectors[0][1]),
                  static_cast<float>(eigen.vectors[0][2]));
    const glm::vec3 centre = glm::vec3(centroid);
    if (n == 1 || eigen.values[0] <= 0.0 || !finite(axis)) return {{centre, 0.0f}, {centre, 0.0f}};

    // Arc parameter of every vertex, first from the straight principal axis.
    std::vector<float> along(n);
    float lowest = std::numeric_limits<float>::max(),
          highest = std::numeric_limits<float>::lowest();
    double mean_offset = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        const glm::vec3 d = positions[vertices[i]] - centre;
        along[i] = glm::dot(d, axis);
        lowest = std::min(lowest, along[i]);
        highest = std::max(highest, along[i]);
        mean_offset += glm::length(d - along[i] * axis);
    }
    float length = highest - lowest;
    mean_offset /= static_cast<double>(n);
    if (!(length > 0.0f)) return {{centre, 0.0f}, {centre, 0.0f}};
    for (float& a : along)
        a = (a - lowest) / length;
    // Along a bent piece (a hook) the straight axis mixes the arms; the distance over the
    // piece's own surface does not. A straight piece keeps the axis, which is exact for it
    // (the surface distance wanders around caps). Bent: its vertices lie farther from the
    // straight axis, on average, than its thickness across the bend.
    const double thickness_across =
        std::sqrt(2.0 * std::max(eigen.values[2], 0.0) / static_cast<double>(n));
    if (mean_offset > 1.5 * thickness_across)
        if (const float surface_length = surface_arc(positions, triangles, vertices, along);
            surface_length > 0.0f)
            length = std::max(length, surface_length);
    // Thickness from the smallest spread (a bend inflates the other one): vertices on a tube
    // of radius r spread r²/2 in each direction across it.
    const double thickness = thickness_across;
    const int segments =
        thickness > 1e-6 * length
            ? std::clamp(static_cast<int>(static_cast<double>(length) / (2.0 * thickness)), 1, 32)
            : (mean_offset > 1e-6 * length ? 32 : 1);

    // Principal curve: bin the vertices by arc fraction, put a skeleton point at each bin's
    // centre, extend the ends to the outermost vertices, re-project, repeat. A bent branch gets
    // a bent skeleton. A bin's centre c and radius r solve c + r·n_i ≈ v_i in least squares
    // (every vertex of a tube lies one radius along its normal from the axis), which stays on
    // the axis when a bin holds only part of a ring; the centroid would not. Bins whose
    // normals do not spread (caps, flat pieces) fall back to the centroid.
    std::vector<glm::vec3> line;
    std::vector<float> line_radius;  // < 0: unknown, measured below
    std::vector<int> bin_of(n);
    for (int pass = 0; pass < 4; ++pass) {
        struct Bin {
            glm::dvec3 sum_position{0.0}, sum_normal{0.0};
            double sum_normal2 = 0.0, sum_normal_position = 0.0;
            std::size_t members = 0;
        };
        std::vector<Bin> bins(segments + 1);
        for (std::size_t i = 0; i < n; ++i) {
            bin_of[i] =
                std::clamp(static_cast<int>(std::lround(along[i] * static_cast<float>(segments))),
                           0, segments);
            Bin& bin = bins[bin_of[i]];
            const glm::dvec3 v(positions[vertices[i]]);
            const glm::dvec3 normal(normals[vertices[i]]);
            bin.sum_position += v;
            bin.sum_normal += normal;
            bin.sum_normal2 += glm::dot(normal, normal);
            bin.sum_normal_position += glm::dot(normal, v);
            ++bin.members;
        }
        std::vector<glm::vec3> next;
        std::vector<float> next_radius;
        for (const Bin& bin : bins) {
            // A bin of one or two vertices (where a ring is cut by the slicing) says nothing
            // about where the axis is.
            if (bin.members < 3) continue;
            const auto count = static_cast<double>(bin.members);
            const glm::dvec3 mean = bin.sum_position / count;
            const double spread =
                bin.sum_normal2 - glm::dot(bin.sum_normal, bin.sum_normal) / count;
            if (spread > 0.2 * count) {
                const double r =
                    (bin.sum_normal_position - glm::dot(bin.sum_normal, bin.sum_position) / count) /
                    spread;
                next.push_back(glm::vec3(mean - r * bin.sum_normal / count));
                next_radius.push_back(static_cast<float>(std::abs(r)));
            } else {
                next.push_back(glm::vec3(mean));
                next_radius.push_back(-1.0f);
            }
        }
        if (next.size() < 2) break;  // keep the previous line (or the straight axis below)
        // Extend both ends along their end segments to the farthest vertex at that end.
        const glm::vec3 first_direction = glm::normalize(next[1] - next[0]);
        const glm::vec3 last_direction =
            glm::normalize(next[next.size() - 1] - next[next.size() - 2]);
        float behind = 0.0f, beyond = 0.0f;
        int first_bin = 0, last_bin = segments;
        while (bins[first_bin].members < 3)
            ++first_bin;
        while (bins[last_bin].members < 3)
            --last_bin;
        for (std::size_t i = 0; i < n; ++i) {
            const glm::vec3 p = positions[vertices[i]];
            if (bin_of[i] <= first_bin)
                behind = std::min(behind, glm::dot(p - next.front(), first_direction));
            if (bin_of[i] >= last_bin)
                beyond = std::max(beyond, glm::dot(p - next.back(), last_direction));
        }
        if (finite(first_direction)) next.front() += behind * first_direction;
        if (finite(last_direction)) next.back() += beyond * last_direction;
        line = std::move(next);
        line_radius = std::move(next_radius);
        const float total = polyline_length(line);
        if (!(total > 0.0f)) break;
        for (std::size_t i = 0; i < n; ++i)
            along[i] = project_onto_polyline(line, positions[vertices[i]]).arc / total;
    }
    if (line.size() < 2) {
        line = {centre + lowest * axis, centre + highest * axis};
        line_radius = {-1.0f, -1.0f};
    }

    // Points without a fitted radius: the largest distance from the line among the vertices
    // whose closest point lies nearest that skeleton point.
    std::vector<float> arc_of_point(line.size(), 0.0f);
    for (std::size_t k = 1; k < line.size(); ++k)
        arc_of_point[k] = arc_of_point[k - 1] + glm::distance(line[k - 1], line[k]);
    std::vector<float> radius(line.size(), 0.0f);
    std::vector<bool> has_radius(line.size(), false);
    for (std::size_t k = 0; k < line.size(); ++k)
        if (line_radius[k] >= 0.0f) {
            radius[k] = line_radius[k];
            has_radius[k] = true;
        }
    std::vector<bool> measured(line.size(), false);
    for (std::size_t i = 0; i < n; ++i) {
        const PolylineProjection projection = project_onto_polyline(line, positions[vertices[i]]);
        const auto nearest = static_cast<std::size_t>(
            std::min_element(arc_of_point.begin(), arc_of_point.end(),
                             [&](float a, float b) {
                                 return std::abs(a - projection.arc) < std::abs(b - projection.arc);
                             }) -
            arc_of_point.begin());
        if (line_radius[nearest] >= 0.0f) continue;
        radius[nearest] = std::max(radius[nearest], projection.distance);
        measured[nearest] = true;
    }
    for (std::size_t k = 0; k < line.size(); ++k)
        has_radius[k] = has_radius[k] || measured[k];
    // A point no vertex chose takes its neighbours' radius (interpolated by arc length).
    for (std::size_t k = 0; k < line.size(); ++k) {
        if (has_radius[k]) continue;
        std::size_t before = k, after = k;
        while (before > 0 && !has_radius[before])
            --before;
        while (after + 1 < line.size() && !has_radius[after])
            ++after;
        if (has_radius[before] && has_radius[after] && arc_of_point[after] > arc_of_point[before]) {
            const float s = (arc_of_point[k] - arc_of_point[before]) /
                            (arc_of_point[after] - arc_of_point[before]);
            radius[k] = radius[before] + s * (radius[after] - radius[before]);
        } else {
            radius[k] = has_radius[before] ? radius[before] : radius[after];
        }
    }
    std::vector<SkeletonPoint> skeleton(line.size());
    for (std::size_t k = 0; k < line.size(); ++k)
        skeleton[k] = {line[k], radius[k]};
    if (skeleton.front().position.y > skeleton.back().position.y)
        std::reverse(skeleton.begin(), skeleton.end());
    return skeleton;
}

SkeletonDistance distance_to_skeleton(std::span<const SkeletonPoint> skeleton, glm::vec3 point) {
    assert(!skeleton.empty());
    const float length = skeleton_length(skeleton);
    SkeletonDistance best{glm::distance(point, skeleton[0].position), skeleton[0].radius, 0.0f};
    float walked = 0.0f;
    for (std::size_t i = 1; i < skeleton.size(); ++i) {
        const TubeSegment segment{0,
                                  skeleton[i - 1].position,
                                  skeleton[i].position,
                                  skeleton[i - 1].radius,
                                  skeleton[i].radius,
                                  walked,
                                  glm::distance(skeleton[i - 1].position, skeleton[i].position),
                                  length};
        const TubeHit hit = tube_distance(segment, point);
        if (i == 1 || hit.gap() < best.gap()) best = {hit.axis_distance, hit.radius, hit.parameter};
        walked += segment.arc_length;
    }
    return best;
}

std::vector<std::uint32_t> nearest_branch_surface(std::span<const Branch> branches,
                                                  std::span<const glm::vec3> points) {
    assert(!branches.empty());
    TubeGrid grid(skeletons_of(branches));
    std::vector<std::uint32_t> nearest(points.size(), 0);
    for (std::size_t i = 0; i < points.size(); ++i) {
        const auto [segment, hit] = grid.nearest(
            points[i], [](const TubeHit& h) { return std::abs(h.gap()); },
            [](std::uint32_t) { return false; });
        if (segment) nearest[i] = segment->branch;
    }
    return nearest;
}

// -------------------------------------------------------------------------------------------------
// Inference.

namespace {

enum class PieceKind { bark, leaf, loose };

struct Piece {
    std::vector<std::uint32_t> vertices;
    PieceKind kind = PieceKind::bark;
    float area = 0.0f;
    float extent = 0.0f;  // bounding-box diagonal
    glm::vec3 lowest{0.0f};
    std::int32_t group = -1;  // the one group all its vertices are in, or -1
    // Bark only:
    std::vector<SkeletonPoint> skeleton;  // base to tip once oriented
    std::uint32_t branch = 0;             // index into the bark list
};

struct Candidate {
    std::uint32_t branch;
    float gap;
    float score;    // gap in units of the candidate's radius there: −1 = on its axis
    float radius;   // candidate's radius at the closest point
    float key = 0;  // what parents are ranked by (smaller is better)
};

// How far along `branch` (arc length from its first point) its axis stays inside the tube of
// `other`: where it comes out of it. The whole length when it never does.
float exit_arc(std::span<const SkeletonPoint> branch, std::span<const SkeletonPoint> other) {
    float walked = 0.0f;
    float previous_gap = distance_to_skeleton(other, branch.front().position).gap();
    if (previous_gap >= 0.0f) return 0.0f;
    for (std::size_t i = 1; i < branch.size(); ++i) {
        const glm::vec3 a = branch[i - 1].position, b = branch[i].position;
        const float length = glm::distance(a, b);
        const float radius =
            std::max(std::min(branch[i - 1].radius, branch[i].radius), 1e-6f * length);
        const int steps = std::clamp(static_cast<int>(std::ceil(4.0f * length / radius)), 1, 256);
        for (int k = 1; k <= steps; ++k) {
            const float f = static_cast<float>(k) / static_cast<float>(steps);
            const float gap = distance_to_skeleton(other, glm::mix(a, b, f)).gap();
            if (gap >= 0.0f) {
                // Linear interpolation between the last point inside and the first outside.
                const float inside =
                    (static_cast<float>(k - 1) + previous_gap / (previous_gap - gap)) /
                    static_cast<float>(steps);
                return walked + inside * length;
            }
            previous_gap = gap;
        }
        walked += length;
    }
    return walked;
}

// Per candidate branch, the closest approach of its tube to p among segments within reach.
std::vector<Candidate> candidates_near(TubeGrid& grid, glm::vec3 p, float reach, std::uint32_t self,
                                       float tiny) {
    std::vector<Candidate> found;
    grid.visit_near(p, reach, [&](const TubeSegment& s, const TubeHit& hit) {
        if (s.branch == self) return;
        const float score = hit.gap() / std::max(hit.radius, tiny);
        auto existing = std::find_if(found.begin(), found.end(),
                                     [&](const Candidate& c) { return c.branch == s.branch; });
        if (existing == found.end())
            found.push_back({s.branch, hit.gap(), score, hit.radius});
        else if (score < existing->score)
            *existing = {s.branch, hit.gap(), score, hit.radius};
    });
    return found;
}

std::string describe_point(glm::vec3 p) {
    char buffer[96];
    std::snprintf(buffer, sizeof buffer, "(%.3g, %.3g, %.3g)", static_cast<double>(p.x),
                  static_cast<double>(p.y), static_cast<double>(p.z));
    return buffer;
}

}  // namespace

Result<InferredTree> infer_hierarchy(const ImportedMesh& mesh, const std::string& where) {
    if (Status valid = check_imported_mesh(mesh, where); !valid) return valid.error();
    InferredTree result;
    InferenceReport& report = result.report;
    const std::size_t vertex_count = mesh.vertex_count();

    glm::vec3 lower = mesh.positions.front(), upper = mesh.positions.front();
    for (const glm::vec3& p : mesh.positions) {
        lower = glm::min(lower, p);
        upper = glm::max(upper, p);
    }
    const float size = std::max(glm::length(upper - lower), 1e-30f);
    const float tiny = 1e-6f * size;

    const MeshComponents components = connected_components(mesh.positions, mesh.indices, tiny);
    report.components = components.count;
    report.welded_vertices = components.welded_vertices;
    if (components.welded_vertices > 0)
        report.notes.push_back(text("welded ", components.welded_vertices,
                                    " vertices to their pieces by position (seams)"));

    // Pieces: vertices, area, flatness (how much its faces agree on one normal direction).
    std::vector<Piece> pieces(components.count);
    for (std::uint32_t v = 0; v < vertex_count; ++v)
        pieces[components.component_of_vertex[v]].vertices.push_back(v);
    std::vector<std::array<std::array<double, 3>, 3>> normal_moment(components.count);
    std::vector<std::vector<std::uint32_t>> piece_triangles(components.count);
    for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
        const glm::vec3 a = mesh.positions[mesh.indices[t]];
        const glm::vec3 n = glm::cross(mesh.positions[mesh.indices[t + 1]] - a,
                                       mesh.positions[mesh.indices[t + 2]] - a);
        const float twice_area = glm::length(n);
        const std::uint32_t piece = components.component_of_vertex[mesh.indices[t]];
        pieces[piece].area += 0.5f * twice_area;
        piece_triangles[piece].insert(piece_triangles[piece].end(),
                                      mesh.indices.begin() + static_cast<std::ptrdiff_t>(t),
                                      mesh.indices.begin() + static_cast<std::ptrdiff_t>(t + 3));
        if (twice_area <= 0.0f) continue;
        const glm::dvec3 unit = glm::dvec3(n) / static_cast<double>(twice_area);
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                normal_moment[piece][i][j] += 0.5 * twice_area * unit[i] * unit[j];
    }
    std::size_t leaf_pieces = 0, loose_pieces = 0;
    for (std::uint32_t c = 0; c < components.count; ++c) {
        Piece& piece = pieces[c];
        glm::vec3 lo = mesh.positions[piece.vertices.front()], hi = lo;
        std::size_t leaf_votes = 0;
        piece.lowest = lo;
        for (std::uint32_t v : piece.vertices) {
            lo = glm::min(lo, mesh.positions[v]);
            hi = glm::max(hi, mesh.positions[v]);
            if (mesh.positions[v].y < piece.lowest.y) piece.lowest = mesh.positions[v];
            if (mesh.materials[v] == Material::leaf) ++leaf_votes;
        }
        piece.extent = glm::length(hi - lo);
        if (!mesh.groups.empty()) {
            const std::uint32_t g = mesh.groups[piece.vertices.front()];
            piece.group = std::all_of(piece.vertices.begin(), piece.vertices.end(),
                                      [&](std::uint32_t v) { return mesh.groups[v] == g; })
                              ? static_cast<std::int32_t>(g)
                              : -1;
        }
        if (!(piece.area > 0.0f)) {
            piece.kind = PieceKind::loose;
            ++loose_pieces;
            continue;
        }
        double trace = 0.0;
        for (int i = 0; i < 3; ++i)
            trace += normal_moment[c][i][i];
        const double flatness = symmetric_eigen(normal_moment[c]).values[0] / trace;
        const bool flat_and_small = flatness >= 0.8 && piece.extent <= 0.05f * size;
        if (2 * leaf_votes > piece.vertices.size() || flat_and_small) {
            piece.kind = PieceKind::leaf;
            ++leaf_pieces;
        }
    }

    std::vector<std::uint32_t> bark;  // piece indices of the branches
    for (std::uint32_t c = 0; c < components.count; ++c)
        if (pieces[c].kind == PieceKind::bark) {
            pieces[c].branch = static_cast<std::uint32_t>(bark.size());
            bark.push_back(c);
        }
    if (bark.empty())
        return Error{where +
                     ": no bark to build branches from: every piece of the mesh is a "
                     "leaf (leaf material, or small and flat)"};
    if (bark.size() == 1)
        return Error{where +
                     ": the bark is one connected piece, so its branches cannot be told apart; "
                     "give the hierarchy in a skeleton file (" +
                     where + " → <name>.skeleton.json beside it, see docs/skeleton-format.md)"};
    report.branches = bark.size();
    report.leaves = leaf_pieces;

    for (std::uint32_t c : bark)
        pieces[c].skeleton =
            fit_skeleton(mesh.positions, mesh.normals, piece_triangles[c], pieces[c].vertices);

    // Trunk: the lowest of the large pieces (a fifth of the largest area or more).
    float largest_area = 0.0f;
    for (std::uint32_t c : bark)
        largest_area = std::max(largest_area, pieces[c].area);
    std::uint32_t trunk = bark.front();
    for (std::uint32_t c : bark)
        if (pieces[c].area >= 0.2f * largest_area && (pieces[trunk].area < 0.2f * largest_area ||
                                                      pieces[c].lowest.y < pieces[trunk].lowest.y))
            trunk = c;
    const std::uint32_t trunk_branch = pieces[trunk].branch;
    report.notes.push_back(
        text(components.count, " pieces: ", bark.size(), " branches, ", leaf_pieces, " leaves",
             loose_pieces ? ", " : "", loose_pieces ? std::to_string(loose_pieces) : "",
             loose_pieces ? " without area" : "", "; trunk = the lowest large piece (",
             pieces[trunk].vertices.size(), " vertices, base at ",
             describe_point(pieces[trunk].skeleton.front().position), ")"));

    // Orientation: the base is the thicker end when the branch clearly tapers, else the end that
    // touches another branch. When both ends touch, the thicker end, then the end held more
    // deeply, then the lower end.
    std::vector<std::vector<SkeletonPoint>> skeletons(bark.size());
    for (std::uint32_t b = 0; b < bark.size(); ++b)
        skeletons[b] = pieces[bark[b]].skeleton;
    TubeGrid grid(skeletons);
    // An end touches another branch when its own tube, doubled, reaches that branch's bark.
    auto touch_reach = [&](float own_radius) { return std::max(2.0f * own_radius, 1e-4f * size); };
    for (std::uint32_t b = 0; b < bark.size(); ++b) {
        if (b == trunk_branch) continue;
        std::vector<SkeletonPoint>& skeleton = pieces[bark[b]].skeleton;
        std::array<float, 2> best_score{};
        std::array<bool, 2> touching{};
        for (int end = 0; end < 2; ++end) {
            const SkeletonPoint& point = end == 0 ? skeleton.front() : skeleton.back();
            const float reach = touch_reach(point.radius);
            best_score[end] = std::numeric_limits<float>::max();
            for (const Candidate& c : candidates_near(grid, point.position, reach, b, tiny))
                if (c.gap <= reach) {
                    touching[end] = true;
                    best_score[end] = std::min(best_score[end], c.score);
                }
        }
        const float r0 = skeleton.front().radius, r1 = skeleton.back().radius;
        bool base_is_back = false;
        if (r1 > 1.5f * r0 || r0 > 1.5f * r1)
            base_is_back = r1 > r0;  // a clear taper: branches are thickest at their base
        else if (touching[0] != touching[1])
            base_is_back = touching[1];
        else if (touching[0] && touching[1]) {
            if (r1 > 1.1f * r0 || r0 > 1.1f * r1)
                base_is_back = r1 > r0;
            else if (std::abs(best_score[0] - best_score[1]) > 0.25f)
                base_is_back = best_score[1] < best_score[0];
            // else the lower end (fit_skeleton starts there)
        }
        if (base_is_back) std::reverse(skeleton.begin(), skeleton.end());
    }
    {
        std::vector<SkeletonPoint>& skeleton = pieces[trunk].skeleton;
        if (skeleton.front().position.y > skeleton.back().position.y)
            std::reverse(skeleton.begin(), skeleton.end());
    }
    for (std::uint32_t b = 0; b < bark.size(); ++b)
        skeletons[b] = pieces[bark[b]].skeleton;
    TubeGrid oriented(skeletons);

    // Parents: a branch begins where it comes out of its parent's bark. Among the branches
    // whose tube holds the base, the parent is the one this branch's axis leaves first (a
    // branch that merely crosses the junction still holds the point where the child leaves its
    // parent). When none holds it, the one whose bark is nearest. A branch that starts where
    // this one starts is a sibling, not a parent.
    std::vector<std::int32_t> parent(bark.size(), Branch::no_parent);
    std::vector<float> parent_score(bark.size(), 0.0f);
    std::vector<std::vector<Candidate>> ranked(bark.size());
    auto starts_together = [&](std::uint32_t b, std::uint32_t c) {
        if (c == trunk_branch) return false;
        const SkeletonPoint& base_b = skeletons[b].front();
        const SkeletonPoint& base_c = skeletons[c].front();
        return glm::distance(base_b.position, base_c.position) < base_b.radius + base_c.radius;
    };
    for (std::uint32_t b = 0; b < bark.size(); ++b) {
        if (b == trunk_branch) continue;
        const SkeletonPoint& base = skeletons[b].front();
        const float reach = touch_reach(base.radius);
        std::vector<Candidate> candidates =
            candidates_near(oriented, base.position, reach, b, tiny);
        std::erase_if(candidates, [&](const Candidate& c) {
            return c.gap > reach || starts_together(b, c.branch);
        });
        // Held: the base lies inside the candidate's tube by a quarter of both radii, so that
        // a tube that only grazes it (fitting noise of a few millimetres) does not count.
        auto holds = [&](const Candidate& c) {
            return c.gap < -0.25f * base.radius && c.score < -0.25f;
        };
        const bool held = std::any_of(candidates.begin(), candidates.end(), holds);
        for (Candidate& c : candidates)
            c.key = held ? (holds(c) ? exit_arc(skeletons[b], skeletons[c.branch])
                                     : std::numeric_limits<float>::max())
                         : c.gap;
        std::erase_if(candidates, [](const Candidate& c) {
            return c.key == std::numeric_limits<float>::max();
        });
        std::sort(candidates.begin(), candidates.end(),
                  [&](const Candidate& x, const Candidate& y) {
                      if (std::abs(x.key - y.key) > 1e-3f * base.radius) return x.key < y.key;
                      return x.radius > y.radius;
                  });
        if (candidates.empty()) {
            // Touches nothing: hang it on the branch whose bark is nearest its base.
            const auto [segment, hit] = oriented.nearest(
                base.position, [](const TubeHit& h) { return h.gap(); },
                [&](std::uint32_t c) { return c == b; });
            if (segment) {
                candidates.push_back({segment->branch, hit.gap(),
                                      hit.gap() / std::max(hit.radius, tiny), hit.radius,
                                      hit.gap()});
                report.unattached.push_back(text("branch piece with base at ",
                                                 describe_point(base.position), " (",
                                                 pieces[bark[b]].vertices.size(),
                                                 " vertices) touches no other branch; its "
                                                 "nearest is ",
                                                 hit.gap(), " away, it hangs there"));
            } else {
                // No nearest (a base that is not a finite point): the trunk holds it, loosest.
                const float none = std::numeric_limits<float>::max();
                candidates.push_back({trunk_branch, none, none, 0.0f, none});
                report.unattached.push_back(text("branch piece with base at ",
                                                 describe_point(base.position), " (",
                                                 pieces[bark[b]].vertices.size(),
                                                 " vertices) has no nearest branch; it hangs "
                                                 "on the trunk"));
            }
        }
        ranked[b] = std::move(candidates);
        parent[b] = static_cast<std::int32_t>(ranked[b].front().branch);
        parent_score[b] = ranked[b].front().key;
    }

    // Break cycles: in each, the member held least firmly moves to its best candidate outside
    // its own subtree (or, failing that, the nearest branch outside it).
    for (std::size_t guard = 0; guard <= bark.size(); ++guard) {
        std::vector<int> state(bark.size(), 0);  // 0 unseen, 1 on the current walk, 2 done
        std::vector<std::uint32_t> cycle;
        for (std::uint32_t start = 0; start < bark.size() && cycle.empty(); ++start) {
            std::vector<std::uint32_t> walk;
            std::int32_t at = static_cast<std::int32_t>(start);
            while (at != Branch::no_parent && state[at] == 0) {
                state[at] = 1;
                walk.push_back(static_cast<std::uint32_t>(at));
                at = parent[at];
            }
            if (at != Branch::no_parent && state[at] == 1)
                cycle.assign(std::find(walk.begin(), walk.end(), static_cast<std::uint32_t>(at)),
                             walk.end());
            for (std::uint32_t w : walk)
                state[w] = 2;
        }
        if (cycle.empty()) break;
        const std::uint32_t weakest = *std::max_element(
            cycle.begin(), cycle.end(),
            [&](std::uint32_t x, std::uint32_t y) { return parent_score[x] < parent_score[y]; });
        auto in_subtree = [&](std::uint32_t c) {
            for (std::int32_t at = static_cast<std::int32_t>(c), steps = 0;
                 at != Branch::no_parent && steps <= static_cast<std::int32_t>(bark.size());
                 at = parent[at], ++steps)
                if (static_cast<std::uint32_t>(at) == weakest) return true;
            return false;
        };
        std::int32_t replacement = Branch::no_parent;
        for (const Candidate& c : ranked[weakest])
            if (!in_subtree(c.branch)) {
                replacement = static_cast<std::int32_t>(c.branch);
                parent_score[weakest] = c.key;
                break;
            }
        if (replacement == Branch::no_parent) {
            const auto [segment, hit] = oriented.nearest(
                skeletons[weakest].front().position, [](const TubeHit& h) { return h.gap(); },
                [&](std::uint32_t c) { return in_subtree(c); });
            replacement = segment ? static_cast<std::int32_t>(segment->branch)
                                  : static_cast<std::int32_t>(trunk_branch);
            parent_score[weakest] = std::numeric_limits<float>::max();
        }
        report.notes.push_back(
            text("broke a cycle of ", cycle.size(), " branches that each held the other's base"));
        parent[weakest] = replacement;
    }

    // Leaves and loose vertices: the branch nearest them (deepest inside, or nearest bark).
    // With groups that are one branch each, a leaf in a branch's group takes that branch.
    std::vector<std::int32_t> branch_of_group(mesh.group_names.size(), -1);
    bool groups_are_branches = !mesh.groups.empty();
    for (std::uint32_t b = 0; b < bark.size() && groups_are_branches; ++b) {
        const std::int32_t g = pieces[bark[b]].group;
        if (g < 0 || branch_of_group[g] != -1)
            groups_are_branches = false;
        else
            branch_of_group[g] = static_cast<std::int32_t>(b);
    }
    report.leaves_by_group = groups_are_branches;
    std::vector<std::uint32_t> branch_of_vertex(vertex_count, 0);
    for (std::uint32_t b = 0; b < bark.size(); ++b)
        for (std::uint32_t v : pieces[bark[b]].vertices)
            branch_of_vertex[v] = b;
    std::size_t far_leaves = 0;
    float farthest_leaf = 0.0f;
    for (Piece& piece : pieces) {
        if (piece.kind == PieceKind::bark) continue;
        std::int32_t chosen = -1;
        if (groups_are_branches && piece.group >= 0) chosen = branch_of_group[piece.group];
        if (chosen < 0) {
            // Measured from the leaf's two ends (its farthest-apart vertices): one is where it
            // hangs on its twig. Its other vertices may brush past other twigs.
            glm::vec3 middle(0.0f);
            for (std::uint32_t v : piece.vertices)
                middle += mesh.positions[v];
            middle /= static_cast<float>(piece.vertices.size());
            auto farthest_from = [&](glm::vec3 from) {
                std::uint32_t best = piece.vertices.front();
                for (std::uint32_t v : piece.vertices)
                    if (glm::distance(mesh.positions[v], from) >
                        glm::distance(mesh.positions[best], from))
                        best = v;
                return best;
            };
            const std::uint32_t one_end = farthest_from(middle);
            const std::uint32_t other_end = farthest_from(mesh.positions[one_end]);
            float best_gap = std::numeric_limits<float>::max();
            for (std::uint32_t v : {one_end, other_end}) {
                const auto [segment, hit] = oriented.nearest(
                    mesh.positions[v], [](const TubeHit& h) { return h.gap(); },
                    [](std::uint32_t) { return false; });
                if (segment && hit.gap() < best_gap) {
                    best_gap = hit.gap();
                    chosen = static_cast<std::int32_t>(segment->branch);
                }
            }
            const float limit = std::max(piece.extent, 1e-3f * size);
            if (piece.kind == PieceKind::leaf && best_gap > limit) {
                ++far_leaves;
                farthest_leaf = std::max(farthest_leaf, best_gap);
            }
        }
        if (chosen < 0) chosen = static_cast<std::int32_t>(trunk_branch);
        for (std::uint32_t v : piece.vertices)
            branch_of_vertex[v] = static_cast<std::uint32_t>(chosen);
        if (piece.kind == PieceKind::loose) report.loose_vertices += piece.vertices.size();
    }
    if (leaf_pieces > 0)
        report.notes.push_back(groups_are_branches ? "leaves took the branch of their group"
                                                   : "leaves took the branch nearest them");
    if (far_leaves > 0)
        report.unattached.push_back(text(far_leaves, " leaves touch no branch (the farthest is ",
                                         farthest_leaf, " away); each went to its nearest branch"));
    if (report.loose_vertices > 0)
        report.notes.push_back(text(report.loose_vertices,
                                    " vertices without triangles went to their nearest branch"));

    // Parents first: breadth-first from the trunk, children in order along their parent.
    std::vector<std::vector<std::uint32_t>> children(bark.size());
    std::vector<float> attach(bark.size(), 0.0f);
    for (std::uint32_t b = 0; b < bark.size(); ++b) {
        if (parent[b] == Branch::no_parent) continue;
        children[parent[b]].push_back(b);
        attach[b] =
            distance_to_skeleton(skeletons[parent[b]], skeletons[b].front().position).parameter;
    }
    for (auto& list : children)
        std::stable_sort(list.begin(), list.end(),
                         [&](std::uint32_t x, std::uint32_t y) { return attach[x] < attach[y]; });
    std::vector<std::uint32_t> order_of_visit = {trunk_branch};
    std::vector<std::uint32_t> new_index(bark.size(), 0);
    for (std::size_t i = 0; i < order_of_visit.size(); ++i) {
        new_index[order_of_visit[i]] = static_cast<std::uint32_t>(i);
        for (std::uint32_t child : children[order_of_visit[i]])
            order_of_visit.push_back(child);
    }
    assert(order_of_visit.size() == bark.size());

    TreeModel& model = result.model;
    model.branches.resize(bark.size());
    for (std::size_t i = 0; i < order_of_visit.size(); ++i) {
        const std::uint32_t b = order_of_visit[i];
        Branch& branch = model.branches[i];
        const Piece& piece = pieces[bark[b]];
        branch.name = groups_are_branches ? mesh.group_names[piece.group] : text("branch_", i);
        branch.skeleton = skeletons[b];
        if (parent[b] == Branch::no_parent) {
            branch.parent = Branch::no_parent;
            branch.order = 1;
        } else {
            branch.parent = static_cast<std::int32_t>(new_index[parent[b]]);
            branch.order = model.branches[branch.parent].order + 1;
            branch.attach_parameter = attach[b];
        }
    }
    model.mesh.positions = mesh.positions;
    model.mesh.normals = mesh.normals;
    model.mesh.uvs = mesh.uvs;
    model.mesh.indices = mesh.indices;
    model.mesh.materials = mesh.materials;
    model.mesh.branch_ids.resize(vertex_count);
    for (std::uint32_t v = 0; v < vertex_count; ++v)
        model.mesh.branch_ids[v] = new_index[branch_of_vertex[v]];
    return result;
}

}  // namespace treecage
