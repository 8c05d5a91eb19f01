#include "treecage/deform/binding.hpp"

#include <omp.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <new>
#include <numeric>
#include <sstream>
#include <tuple>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include <glm/geometric.hpp>

#include "fan_normal.hpp"
#include "treecage/deform/mean_value_coordinates.hpp"

namespace treecage {

void Binding::FreeStorage::operator()(std::byte* p) const {
    ::operator delete (p, std::align_val_t{64});
}

std::span<const float> Binding::carry_weights(std::size_t cage) const {
    assert(cage < cages_.size());
    return carry_weights_.subspan(carry_offsets_[cage],
                                  carry_offsets_[cage + 1] - carry_offsets_[cage]);
}

namespace {

constexpr std::size_t storage_alignment = 64;
constexpr std::size_t lanes = Binding::lanes;
static_assert(detail::fan_start_bit == 0x80000000u);

template <class... Parts>
Error error(const Parts&... parts) {
    std::ostringstream out;
    out << "binding: ";
    (out << ... << parts);
    return Error{out.str()};
}

bool finite3(const glm::vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

std::size_t round_up(std::size_t n, std::size_t multiple) {
    return (n + multiple - 1) / multiple * multiple;
}

// Offsets of the arrays that share the binding's one allocation.
struct ArenaPlan {
    std::size_t size = 0;
    template <class T>
    std::size_t add(std::size_t count, std::size_t alignment = alignof(T)) {
        size = round_up(size, std::max(alignment, alignof(T)));
        const std::size_t offset = size;
        size += count * sizeof(T);
        return offset;
    }
};

// A hint, not a requirement: back a large buffer with transparent huge pages where the system
// offers them on request (Linux with THP in "madvise" mode). Binding touches hundreds of MB of
// fresh memory, and in a VM every 4 KB page fault is expensive; the deformer streams the same
// memory every frame and misses the TLB less. Must come before the first touch.
void advise_huge_pages(void* data, std::size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    constexpr std::uintptr_t huge = std::uintptr_t{2} << 20;
    const auto at = reinterpret_cast<std::uintptr_t>(data);
    const std::uintptr_t begin = (at + huge - 1) & ~(huge - 1);
    const std::uintptr_t end = (at + bytes) & ~(huge - 1);
    if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
#else
    (void)data;
    (void)bytes;
#endif
}

// The builder's big temporaries: uninitialised (every element is written before it is read, so
// zeroing would only cost page faults and a memset), huge-page advised.
template <class T>
class Scratch {
public:
    explicit Scratch(std::size_t size)
        : data_(std::make_unique_for_overwrite<T[]>(size)), size_(size) {
        advise_huge_pages(data_.get(), size * sizeof(T));
    }
    T& operator[](std::size_t i) { return data_[i]; }
    const T& operator[](std::size_t i) const { return data_[i]; }
    T* data() { return data_.get(); }
    const T* data() const { return data_.get(); }
    std::size_t size() const { return size_; }
    T* begin() { return data_.get(); }
    T* end() { return data_.get() + size_; }

private:
    std::unique_ptr<T[]> data_;
    std::size_t size_;
};

// How close a point is to the surface of a parent branch, for the seam collar: 1 on and inside
// it, falling smoothly (C¹) to 0 at `width` parent radii outside it. junction: the parent's
// skeleton around the joint, as a polyline of centres and radii.
double seam_proximity(std::span<const SkeletonPoint> junction, const glm::dvec3& p, double width) {
    if (width <= 0.0 || junction.empty()) return 0.0;
    double excess = std::numeric_limits<double>::max();  // (distance − r) / (width · r), least
    auto consider = [&](const glm::dvec3& q, double r) {
        if (r > 0.0) excess = std::min(excess, (glm::distance(p, q) - r) / (width * r));
    };
    if (junction.size() == 1) consider(glm::dvec3(junction[0].position), junction[0].radius);
    for (std::size_t i = 0; i + 1 < junction.size(); ++i) {
        const glm::dvec3 a(junction[i].position), b(junction[i + 1].position);
        const glm::dvec3 ab = b - a;
        const double length_squared = glm::dot(ab, ab);
        const double t =
            length_squared > 0.0 ? std::clamp(glm::dot(p - a, ab) / length_squared, 0.0, 1.0) : 0.0;
        consider(a + t * ab, double(junction[i].radius) +
                                 t * double(junction[i + 1].radius - junction[i].radius));
    }
    if (excess <= 0.0) return 1.0;
    if (excess >= 1.0) return 0.0;
    return 1.0 - excess * excess * (3.0 - 2.0 * excess);
}

// Chains a vertex's incident triangles (v, b, c), given as pairs (b, c), into fans of
// neighbours b0 c0=b1 c1=b2 …, so that the normal costs one cross product per triangle and one
// index per neighbour. Open fans start where no other triangle ends; the rest are closed loops.
// Writes at most 2·pairs.size() entries to `out`, returns how many; `used` is scratch.
std::size_t build_fans(std::span<const std::array<std::uint32_t, 2>> pairs, std::vector<char>& used,
                       std::uint32_t* out) {
    const std::size_t k = pairs.size();
    used.assign(k, 0);
    std::size_t written = 0;
    for (std::size_t remaining = k; remaining > 0;) {
        std::size_t start = k;
        for (std::size_t i = 0; i < k && start == k; ++i) {
            if (used[i]) continue;
            bool continues_another = false;
            for (std::size_t j = 0; j < k && !continues_another; ++j)
                continues_another = !used[j] && j != i && pairs[j][1] == pairs[i][0];
            if (!continues_another) start = i;
        }
        if (start == k)  // only closed loops are left
            start = static_cast<std::size_t>(std::find(used.begin(), used.end(), 0) - used.begin());
        used[start] = 1;
        --remaining;
        out[written++] = pairs[start][0] | detail::fan_start_bit;
        std::uint32_t tail = out[written++] = pairs[start][1];
        for (bool extended = true; extended && remaining > 0;) {
            extended = false;
            for (std::size_t j = 0; j < k; ++j)
                if (!used[j] && pairs[j][0] == tail) {
                    used[j] = 1;
                    --remaining;
                    tail = out[written++] = pairs[j][1];
                    extended = true;
                    break;
                }
        }
    }
    return written;
}

// The four-neighbour stencils of a block of `lanes` vertices, when all of them are regular: a
// single closed fan of an even number k ≥ 4 of neighbours f₀ … f_{k−1} (an inner vertex of a
// tube or any closed surface; not a boundary, a hard edge, a leaf's rim). Its chords through
// the vertex are f_i − f_{i+k/2}; the stencil takes the two most nearly orthogonal (a sine of
// at least ½), ordered so that their cross product points along the fan normal. A block that
// was uniform gets the same chords in every lane (the best for its worst lane), so it stays
// uniform. Writes rows a, b, c, d (lanes entries each, no fan_start_bit) to `out`; false if a
// vertex is not regular or no chord pair is good enough. frame: the block's fan frames.
bool stencil_chords(const float* positions, const std::uint32_t* fans, const std::size_t* offsets,
                    const std::uint32_t* counts, std::size_t first_vertex,
                    const detail::FrameBlock& frame, std::uint32_t* out) {
    constexpr std::uint32_t index_bits = ~detail::fan_start_bit;
    constexpr std::size_t most_neighbours = 16;
    const std::uint32_t* fan[lanes];
    std::size_t k[lanes];
    for (std::size_t l = 0; l < lanes; ++l) {
        const std::size_t v = first_vertex + l;
        const std::uint32_t* f = fans + offsets[v];
        const std::size_t count = counts[v];
        if (count < 5 || count % 2 == 0 || count - 1 > most_neighbours || !frame.valid[l])
            return false;
        if (!(f[0] & detail::fan_start_bit) || f[count - 1] != (f[0] & index_bits)) return false;
        for (std::size_t j = 1; j < count; ++j)
            if (f[j] & detail::fan_start_bit) return false;
        fan[l] = f;
        k[l] = count - 1;
    }
    auto point = [&](std::uint32_t v) {
        const float* p = positions + 3 * std::size_t(v & index_bits);
        return glm::dvec3(p[0], p[1], p[2]);
    };
    auto chord = [&](std::size_t l, std::size_t i) {
        return point(fan[l][i]) - point(fan[l][i + k[l] / 2]);
    };
    auto sine = [&](std::size_t l, std::size_t i, std::size_t j) {
        const glm::dvec3 a = chord(l, i), b = chord(l, j);
        const double scale = glm::length(a) * glm::length(b);
        return scale > 0.0 ? glm::length(glm::cross(a, b)) / scale : 0.0;
    };
    auto write = [&](std::size_t l, std::size_t i, std::size_t j) {
        const glm::dvec3 n = glm::cross(chord(l, i), chord(l, j));
        const glm::dvec3 fan_normal(frame.nx[l], frame.ny[l], frame.nz[l]);
        if (glm::dot(n, fan_normal) < 0.0) std::swap(i, j);
        const std::size_t half = k[l] / 2;
        out[0 * lanes + l] = fan[l][i] & index_bits;
        out[1 * lanes + l] = fan[l][i + half] & index_bits;
        out[2 * lanes + l] = fan[l][j] & index_bits;
        out[3 * lanes + l] = fan[l][j + half] & index_bits;
    };
    constexpr double least_sine = 0.5;
    // Same relative fans in every lane (a uniform stretch of a ring): common chords.
    bool alike = true;
    for (std::size_t l = 1; l < lanes && alike; ++l) {
        alike = k[l] == k[0];
        for (std::size_t j = 0; j < k[0] && alike; ++j)
            alike = (fan[l][j] & index_bits) - (fan[0][j] & index_bits) == std::uint32_t(l);
    }
    if (alike) {
        double best = 0.0;
        std::size_t best_i = 0, best_j = 0;
        for (std::size_t i = 0; i < k[0] / 2; ++i)
            for (std::size_t j = i + 1; j < k[0] / 2; ++j) {
                double worst = 1.0;
                for (std::size_t l = 0; l < lanes; ++l)
                    worst = std::min(worst, sine(l, i, j));
                if (worst > best) best = worst, best_i = i, best_j = j;
            }
        if (best >= least_sine) {
            for (std::size_t l = 0; l < lanes; ++l)
                write(l, best_i, best_j);
            return true;
        }
    }
    for (std::size_t l = 0; l < lanes; ++l) {
        double best = 0.0;
        std::size_t best_i = 0, best_j = 0;
        for (std::size_t i = 0; i < k[l] / 2; ++i)
            for (std::size_t j = i + 1; j < k[l] / 2; ++j)
                if (const double s = sine(l, i, j); s > best) best = s, best_i = i, best_j = j;
        if (best < least_sine) return false;
        write(l, best_i, best_j);
    }
    return true;
}

}  // namespace

class BindingBuilder {
public:
    static Result<Binding> build(const Mesh& mesh, const CageRig& rig, const BindOptions& options);
};

Result<Binding> BindingBuilder::build(const Mesh& mesh, const CageRig& rig,
                                      const BindOptions& options) {
    using Run = Binding::Run;
    const float w = options.global_weight;
    if (!std::isfinite(w) || w < 0.0f || w > 1.0f)
        return error("global weight w = ", w, " is outside [0, 1]");
    const float seam_width = options.seam_width;
    if (!std::isfinite(seam_width) || seam_width < 0.0f || seam_width > max_seam_width)
        return error("seam width ", seam_width, " is outside [0, ", max_seam_width, "]");

    // ---- The mesh.
    const std::size_t vertex_count = mesh.positions.size();
    if (vertex_count == 0) return error("the mesh has no vertices");
    // Fan entries keep a flag in the top bit and the gather needs 3·index in 31 bits.
    if (vertex_count > 0x7fffffffu / 3)
        return error("the mesh has ", vertex_count, " vertices; at most ", 0x7fffffffu / 3,
                     " can be bound");
    if (mesh.branch_ids.size() != vertex_count)
        return error("the mesh has ", mesh.branch_ids.size(), " branch ids for ", vertex_count,
                     " vertices");
    const bool has_normals = !mesh.normals.empty();
    if (has_normals && mesh.normals.size() != vertex_count)
        return error("the mesh has ", mesh.normals.size(), " normals for ", vertex_count,
                     " vertices");
    if (mesh.indices.size() % 3 != 0)
        return error("index count ", mesh.indices.size(), " is not a multiple of 3");
    for (std::size_t v = 0; v < vertex_count; ++v) {
        if (!finite3(mesh.positions[v]))
            return error("vertex ", v, " has a NaN or infinite coordinate");
        if (has_normals && !finite3(mesh.normals[v]))
            return error("the normal of vertex ", v, " is NaN or infinite");
        if (mesh.branch_ids[v] >= rig.branch_cage.size())
            return error("vertex ", v, " is on branch ", mesh.branch_ids[v], ", but the rig knows ",
                         rig.branch_cage.size(), " branches");
    }
    for (std::size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= vertex_count)
            return error("triangle ", i / 3, " uses vertex ", mesh.indices[i], ", out of range (",
                         vertex_count, " vertices)");

    // A small mesh binds faster on one thread than a team takes to wake (the result is the same).
    const int threads = vertex_count < 65536  ? 1
                        : options.threads > 0 ? options.threads
                                              : omp_get_max_threads();

    // ---- The rig.
    const std::size_t cage_count = rig.cages.size();
    if (cage_count == 0) return error("the rig has no cages");
    if (rig.rest_vertices.size() % 3 != 0)
        return error("the rig's rest vertex array has ", rig.rest_vertices.size(),
                     " floats, not a multiple of 3");
    std::vector<int> level(cage_count, 0);
    std::size_t next_vertex = 0;
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        const std::string where =
            "binding: cage " + std::to_string(c) + " (branch " + std::to_string(cage.branch) + ")";
        if (cage.parent != Cage::no_parent &&
            (cage.parent < 0 || static_cast<std::size_t>(cage.parent) >= c))
            return Error{where + ": parent cage " + std::to_string(cage.parent) +
                         " must be an earlier cage (or -1 for a root)"};
        level[c] = cage.parent == Cage::no_parent ? 0 : level[cage.parent] + 1;
        if (cage.first_vertex != next_vertex)
            return Error{where + ": its vertices start at " + std::to_string(cage.first_vertex) +
                         ", expected " + std::to_string(next_vertex) +
                         " (cages lie one after another in the flat layout)"};
        next_vertex += cage.vertex_count;
        if (next_vertex > rig.vertex_count())
            return Error{where + ": its vertices run past the rig's " +
                         std::to_string(rig.vertex_count()) + " cage vertices"};
        if (Status s = validate_cage(rig.cage_vertices(c), cage.triangles, where); !s)
            return s.error();
    }
    if (next_vertex != rig.vertex_count())
        return error("the cages use ", next_vertex, " of the rig's ", rig.vertex_count(),
                     " cage vertices");
    for (std::size_t b = 0; b < rig.branch_cage.size(); ++b)
        if (rig.branch_cage[b] < CageRig::no_cage ||
            rig.branch_cage[b] >= static_cast<std::int32_t>(cage_count))
            return error("branch ", b, " names cage ", rig.branch_cage[b],
                         ", which does not exist");
    const std::size_t control_count = rig.vertex_count();

    // ---- Chains: cage c's chain is its ancestors from the root down to c itself.
    std::vector<std::uint32_t> chain_offsets(cage_count + 1, 0);
    std::vector<std::uint32_t> chain_controls;
    std::vector<std::uint32_t> chain_cages;  // root … c, per chain
    std::vector<std::uint32_t> chain_cage_offsets(cage_count + 1, 0);
    for (std::size_t c = 0; c < cage_count; ++c) {
        const std::size_t first = chain_cages.size();
        for (std::int32_t a = static_cast<std::int32_t>(c); a != Cage::no_parent;
             a = rig.cages[a].parent)
            chain_cages.push_back(static_cast<std::uint32_t>(a));
        std::reverse(chain_cages.begin() + static_cast<std::ptrdiff_t>(first), chain_cages.end());
        chain_cage_offsets[c + 1] = static_cast<std::uint32_t>(chain_cages.size());
        for (std::size_t i = first; i < chain_cages.size(); ++i) {
            const Cage& a = rig.cages[chain_cages[i]];
            for (std::uint32_t k = 0; k < a.vertex_count; ++k)
                chain_controls.push_back(a.first_vertex + k);
        }
        chain_offsets[c + 1] = static_cast<std::uint32_t>(chain_controls.size());
    }
    auto chain_width = [&](std::uint32_t chain) -> std::size_t {
        return chain == Binding::no_chain ? 0 : chain_offsets[chain + 1] - chain_offsets[chain];
    };

    // ---- Runs of consecutive vertices on the same chain, and where their blocks go.
    Scratch<std::uint32_t> vertex_chain(vertex_count);
    for (std::size_t v = 0; v < vertex_count; ++v) {
        const std::int32_t cage = rig.branch_cage[mesh.branch_ids[v]];
        vertex_chain[v] = cage == CageRig::no_cage ? Binding::no_chain : std::uint32_t(cage);
    }
    std::vector<Run> runs;
    Scratch<std::uint32_t> vertex_run(vertex_count);
    std::size_t weight_floats = 0;
    std::size_t max_weights = 0;
    for (std::size_t v = 0; v < vertex_count;) {
        std::size_t end = v + 1;
        while (end < vertex_count && vertex_chain[end] == vertex_chain[v])
            ++end;
        std::fill(vertex_run.begin() + v, vertex_run.begin() + end, std::uint32_t(runs.size()));
        const std::size_t rows = chain_width(vertex_chain[v]) + 3;
        max_weights = std::max(max_weights, rows - 3);
        weight_floats = round_up(weight_floats, storage_alignment / sizeof(float));
        if (weight_floats > std::numeric_limits<std::uint32_t>::max())
            return error("the packed weights would exceed 2^32 floats; use fewer or smaller cages");
        runs.push_back({std::uint32_t(v), std::uint32_t(end - v), vertex_chain[v],
                        std::uint32_t(weight_floats)});
        weight_floats += round_up(end - v, lanes) * rows;
        v = end;
    }
    if (weight_floats > std::numeric_limits<std::uint32_t>::max())
        return error("the packed weights would exceed 2^32 floats; use fewer or smaller cages");

    // ---- Welding for normals: copies of a vertex (same branch, same rest position) whose rest
    // normals agree are one point of a smooth surface cut by a UV seam; they share the fans of
    // all copies, so each sees the whole ring around it. Copies whose normals differ (a hard
    // edge, the two sides of a leaf) stay apart. Copies are bound alike (same branch, same
    // position), so they deform alike and the shared fans stay valid.
    Scratch<std::uint32_t> weld(vertex_count);
    {
        // "Same position" is within 1e-6 of the mesh's size: seam copies computed from cos 0
        // and cos 2π differ in the last bits. Candidates come from a grid of cells a thousand
        // times the tolerance, sorted by a hash of (branch, cell); a vertex that close to a
        // cell's side also looks in the neighbouring cell. weld[v] is the lowest-index vertex
        // that agrees with v, so the result does not depend on any order of processing.
        glm::dvec3 low(std::numeric_limits<double>::max());
        glm::dvec3 high(std::numeric_limits<double>::lowest());
        for (const glm::vec3& p : mesh.positions) {
            low = glm::min(low, glm::dvec3(p));
            high = glm::max(high, glm::dvec3(p));
        }
        const double diagonal = std::max(glm::length(high - low), 1e-30);
        const double tolerance = 1e-6 * diagonal;
        const double cell_size = 1e-3 * diagonal;
        auto cell_key = [&](std::uint32_t v, glm::dvec3 shift) {
            const glm::dvec3 c =
                glm::floor((glm::dvec3(mesh.positions[v]) + shift - low) / cell_size);
            std::uint64_t h = mesh.branch_ids[v];
            for (double x : {c.x, c.y, c.z})  // FNV-style mixing; collisions only add candidates
                h = (h ^ std::uint64_t(std::int64_t(x))) * 0x100000001b3ull;
            return h;
        };
        struct Keyed {
            std::uint64_t key;
            std::uint32_t vertex;
            bool operator<(const Keyed& o) const {
                return key != o.key ? key < o.key : vertex < o.vertex;
            }
        };
        Scratch<Keyed> sorted(vertex_count);
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t v = 0; v < vertex_count; ++v)
            sorted[v] = {cell_key(std::uint32_t(v), glm::dvec3(0.0)), std::uint32_t(v)};
        // Two halves sorted side by side, then merged: the sort is most of the welding's time.
        Keyed* const middle = sorted.begin() + vertex_count / 2;
#pragma omp parallel sections num_threads(std::min(threads, 2))
        {
#pragma omp section
            std::sort(sorted.begin(), middle);
#pragma omp section
            std::sort(middle, sorted.end());
        }
        std::inplace_merge(sorted.begin(), middle, sorted.end());
        auto agree = [&](std::uint32_t a, std::uint32_t b) {
            if (mesh.branch_ids[a] != mesh.branch_ids[b]) return false;
            if (glm::distance(glm::dvec3(mesh.positions[a]), glm::dvec3(mesh.positions[b])) >
                tolerance)
                return false;
            if (!has_normals) return true;
            const glm::vec3 na = mesh.normals[a], nb = mesh.normals[b];
            return glm::dot(na, nb) > 0.9f * glm::length(na) * glm::length(nb);
        };
        auto lowest_in_cell = [&](std::uint32_t v, std::uint64_t key, std::uint32_t best) {
            const Keyed* it = std::lower_bound(sorted.begin(), sorted.end(), Keyed{key, 0u});
            for (; it != sorted.end() && it->key == key && it->vertex < best; ++it)
                if (it->vertex != v && agree(it->vertex, v)) best = it->vertex;
            return best;
        };
#pragma omp parallel for schedule(dynamic, 4096) num_threads(threads)
        for (std::size_t i = 0; i < vertex_count; ++i) {
            const std::uint32_t v = sorted[i].vertex;
            std::uint32_t best = v;
            // Its own cell: the run of equal keys around i, lower indices first.
            std::size_t first = i;
            while (first > 0 && sorted[first - 1].key == sorted[i].key)
                --first;
            for (std::size_t j = first; j < i; ++j)
                if (agree(sorted[j].vertex, v)) {
                    best = sorted[j].vertex;
                    break;
                }
            // Neighbouring cells, when v is within the tolerance of a side.
            glm::dvec3 shift(0.0);
            bool near_side = false;
            for (int axis = 0; axis < 3; ++axis) {
                const double x = (double(mesh.positions[v][axis]) - low[axis]) / cell_size;
                const double f = x - std::floor(x);
                if (f * cell_size < tolerance) shift[axis] = -tolerance, near_side = true;
                if ((1.0 - f) * cell_size < tolerance) shift[axis] = tolerance, near_side = true;
            }
            if (near_side)
                for (int corner = 1; corner < 8; ++corner) {
                    glm::dvec3 s(0.0);
                    bool distinct = true;
                    for (int axis = 0; axis < 3; ++axis)
                        if (corner >> axis & 1) {
                            s[axis] = shift[axis];
                            distinct = distinct && shift[axis] != 0.0;
                        }
                    if (distinct) best = lowest_in_cell(v, cell_key(v, s), best);
                }
            weld[v] = best;
        }
    }

    // ---- Adjacency: each (welded) vertex's incident triangles as fans of neighbours. Filled in
    // parallel, then each list sorted so the result does not depend on the threads' timing.
    const std::size_t triangle_count = mesh.indices.size() / 3;
    auto welded = [&](std::size_t t, int j) { return weld[mesh.indices[3 * t + std::size_t(j)]]; };
    auto degenerate = [&](std::size_t t) {
        return welded(t, 0) == welded(t, 1) || welded(t, 1) == welded(t, 2) ||
               welded(t, 0) == welded(t, 2);
    };
    Scratch<std::uint32_t> incident_offsets(vertex_count + 1);
    std::fill(incident_offsets.begin(), incident_offsets.end(), 0u);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t t = 0; t < triangle_count; ++t)
        if (!degenerate(t))
            for (int j = 0; j < 3; ++j)
                std::atomic_ref<std::uint32_t>(incident_offsets[welded(t, j) + 1])
                    .fetch_add(1, std::memory_order_relaxed);
    for (std::size_t v = 0; v < vertex_count; ++v)
        incident_offsets[v + 1] += incident_offsets[v];
    Scratch<std::array<std::uint32_t, 2>> incident(incident_offsets[vertex_count]);
    {
        Scratch<std::uint32_t> cursor(vertex_count);
        std::copy_n(incident_offsets.begin(), vertex_count, cursor.begin());
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t t = 0; t < triangle_count; ++t) {
            if (degenerate(t)) continue;
            const std::uint32_t a = welded(t, 0), b = welded(t, 1), c = welded(t, 2);
            auto next = [&](std::uint32_t v) {
                return std::atomic_ref<std::uint32_t>(cursor[v]).fetch_add(
                    1, std::memory_order_relaxed);
            };
            incident[next(a)] = {b, c};
            incident[next(b)] = {c, a};
            incident[next(c)] = {a, b};
        }
#pragma omp parallel for schedule(dynamic, 4096) num_threads(threads)
        for (std::size_t v = 0; v < vertex_count; ++v)
            std::sort(incident.begin() + incident_offsets[v],
                      incident.begin() + incident_offsets[v + 1]);
    }
    // Room for each vertex's fans: at most two entries per incident triangle of its weld group.
    Scratch<std::size_t> loose_offsets(vertex_count + 1);
    loose_offsets[0] = 0;
    for (std::size_t v = 0; v < vertex_count; ++v)
        loose_offsets[v + 1] = loose_offsets[v] + 2 * std::size_t(incident_offsets[weld[v] + 1] -
                                                                  incident_offsets[weld[v]]);

    // Fans per vertex, at most two entries per incident triangle of its weld group.
    const auto* positions = reinterpret_cast<const float*>(mesh.positions.data());
    Scratch<std::uint32_t> loose_fans(loose_offsets[vertex_count]);
    Scratch<std::uint32_t> fan_count(vertex_count);
#pragma omp parallel num_threads(threads)
    {
        std::vector<char> used;
#pragma omp for schedule(dynamic, 4096)
        for (std::size_t v = 0; v < vertex_count; ++v) {
            const std::size_t first = incident_offsets[weld[v]];
            fan_count[v] = static_cast<std::uint32_t>(
                build_fans({incident.data() + first, incident_offsets[weld[v] + 1] - first}, used,
                           loose_fans.data() + loose_offsets[v]));
        }
    }
    // Blocks of `lanes` vertices, each lane's fans padded to the block's longest: first in the
    // general layout (an absolute entry per lane and slot).
    const std::size_t block_count = (vertex_count + lanes - 1) / lanes;
    std::vector<std::size_t> general_offsets(block_count + 1, 0);
    for (std::size_t block = 0; block < block_count; ++block) {
        std::uint32_t slots = 0;
        for (std::size_t v = block * lanes; v < std::min(vertex_count, (block + 1) * lanes); ++v)
            slots = std::max(slots, fan_count[v]);
        general_offsets[block + 1] = general_offsets[block] + std::size_t{slots} * lanes;
    }
    Scratch<std::uint32_t> general(general_offsets[block_count]);
    Scratch<float> coordinates(3 * lanes * block_count);
    std::vector<std::uint32_t> block_slots(block_count);

    // Each block's padded fans, then its rest frames (with the deformer's own function, so at
    // rest it finds exactly these), and each rest normal as coordinates in its frame. A lane
    // without a frame (no triangles, zero area) gets only padding, so it never has one, and
    // keeps its normal as it is. A block whose eight vertices are all regular (see
    // stencil_chords) takes its frames from the four-neighbour stencil instead, when it gives
    // every lane a frame. Last, whether the block is uniform: every lane's neighbour in a slot
    // at the same offset from the lane's own vertex (a stretch of a tube's ring).
    Scratch<std::uint32_t> stencil_entries(4 * lanes * block_count);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t block = 0; block < block_count; ++block) {
        const std::size_t first_vertex = block * lanes;
        std::uint32_t* const entries = general.data() + general_offsets[block];
        const auto slots =
            std::uint32_t((general_offsets[block + 1] - general_offsets[block]) / lanes);
        auto pad = [&](std::size_t l) {
            const auto self = std::uint32_t(std::min(first_vertex + l, vertex_count - 1));
            for (std::uint32_t j = 0; j < slots; ++j)
                entries[j * lanes + l] = self | detail::fan_start_bit;
        };
        for (std::size_t l = 0; l < lanes; ++l) {
            pad(l);
            const std::size_t v = first_vertex + l;
            if (v < vertex_count)
                for (std::uint32_t j = 0; j < fan_count[v]; ++j)
                    entries[j * lanes + l] = loose_fans[loose_offsets[v] + j];
        }
        detail::FrameBlock frame;
        detail::surface_frames(positions, entries, slots, first_vertex, vertex_count, frame);
        // The rest normal of each lane, unit: as given, or the fan normal without one.
        glm::vec3 rest_normal[lanes];
        for (std::size_t l = 0; l < lanes; ++l) {
            const std::size_t v = std::min(first_vertex + l, vertex_count - 1);
            const glm::vec3 given = has_normals ? mesh.normals[v] : glm::vec3(0.0f);
            const float given_length = glm::length(given);
            if (given_length > 0.0f)
                rest_normal[l] = given / given_length;
            else if (frame.valid[l])
                rest_normal[l] = glm::vec3(frame.nx[l], frame.ny[l], frame.nz[l]);
            else  // +Y if there is none, as compute_vertex_normals does
                rest_normal[l] = glm::vec3(0.0f, 1.0f, 0.0f);
        }
        std::uint32_t* const stencil = stencil_entries.data() + 4 * lanes * block;
        bool use_stencil = first_vertex + lanes <= vertex_count &&
                           stencil_chords(positions, loose_fans.data(), loose_offsets.data(),
                                          fan_count.data(), first_vertex, frame, stencil);
        detail::FrameBlock stencil_frame;
        if (use_stencil) {
            detail::surface_frames(positions, stencil, 4 | detail::stencil_block_bit, first_vertex,
                                   vertex_count, stencil_frame);
            for (std::size_t l = 0; l < lanes; ++l)
                use_stencil = use_stencil && stencil_frame.valid[l] != 0;
        }
        const detail::FrameBlock& rest_frame = use_stencil ? stencil_frame : frame;
        float* const c_out = coordinates.data() + 3 * lanes * block;
        for (std::size_t l = 0; l < lanes; ++l) {
            // Unit rest normals give unit deformed normals (the frames are orthonormal).
            const glm::vec3 n = rest_normal[l];
            glm::vec3 c;
            if (rest_frame.valid[l]) {
                const detail::FrameBlock& f = rest_frame;
                c = {n.x * f.tx[l] + n.y * f.ty[l] + n.z * f.tz[l],
                     n.x * f.bx[l] + n.y * f.by[l] + n.z * f.bz[l],
                     n.x * f.nx[l] + n.y * f.ny[l] + n.z * f.nz[l]};
            } else {
                // No surface to follow: the normal stays as it is.
                c = n;
                pad(l);
            }
            for (int axis = 0; axis < 3; ++axis)
                c_out[std::size_t(axis) * lanes + l] = c[axis];
        }
        const std::uint32_t* const rows = use_stencil ? stencil : entries;
        const std::uint32_t row_count = use_stencil ? 4 : slots;
        bool uniform = first_vertex + lanes <= vertex_count;
        for (std::uint32_t j = 0; j < row_count && uniform; ++j) {
            const std::uint32_t* row = rows + std::size_t(j) * lanes;
            for (std::size_t l = 1; l < lanes && uniform; ++l)
                uniform = (row[l] & detail::fan_start_bit) == (row[0] & detail::fan_start_bit) &&
                          (row[l] & ~detail::fan_start_bit) - (row[0] & ~detail::fan_start_bit) ==
                              std::uint32_t(l);
        }
        block_slots[block] = row_count | (use_stencil ? detail::stencil_block_bit : 0u) |
                             (uniform ? detail::uniform_block_bit : 0u);
    }
    // Compacted: a uniform block keeps one entry per slot, the offset (and start flag).
    std::vector<std::uint32_t> block_offsets(block_count + 1, 0);
    for (std::size_t block = 0; block < block_count; ++block) {
        const std::uint32_t slots = block_slots[block] & detail::block_slot_mask;
        const bool uniform = block_slots[block] & detail::uniform_block_bit;
        const std::size_t end = block_offsets[block] + std::size_t{slots} * (uniform ? 1 : lanes);
        if (end > std::numeric_limits<std::uint32_t>::max())
            return error("the mesh's adjacency would exceed 2^32 entries");
        block_offsets[block + 1] = static_cast<std::uint32_t>(end);
    }
    const std::size_t fan_entry_count = block_offsets[block_count];

    // ---- One allocation for everything the runtime reads.
    std::size_t carry_total = 0;
    std::vector<std::uint32_t> carry_offsets(cage_count + 1, 0);
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        if (cage.parent != Cage::no_parent)
            carry_total += std::size_t{cage.vertex_count} * rig.cages[cage.parent].vertex_count;
        carry_offsets[c + 1] = static_cast<std::uint32_t>(carry_total);
    }
    ArenaPlan plan;
    const std::size_t at_cages = plan.add<BoundCage>(cage_count);
    const std::size_t at_carry_offsets = plan.add<std::uint32_t>(cage_count + 1);
    const std::size_t at_carry = plan.add<float>(carry_total);
    const std::size_t at_cage_rest = plan.add<float>(3 * control_count);
    const std::size_t at_chain_offsets = plan.add<std::uint32_t>(cage_count + 1);
    const std::size_t at_chain_controls = plan.add<std::uint32_t>(chain_controls.size());
    const std::size_t at_runs = plan.add<Run>(runs.size(), storage_alignment);
    const std::size_t at_weights = plan.add<float>(weight_floats, storage_alignment);
    const std::size_t at_block_offsets =
        plan.add<std::uint32_t>(block_count + 1, storage_alignment);
    const std::size_t at_block_slots = plan.add<std::uint32_t>(block_count, storage_alignment);
    const std::size_t at_fans = plan.add<std::uint32_t>(fan_entry_count, storage_alignment);
    const std::size_t at_normals = plan.add<float>(3 * lanes * block_count, storage_alignment);
    const std::size_t at_reach = plan.add<std::uint32_t>(block_count, storage_alignment);

    Binding binding;
    binding.storage_.reset(
        static_cast<std::byte*>(::operator new (plan.size, std::align_val_t{storage_alignment})));
    binding.storage_size_ = plan.size;
    advise_huge_pages(binding.storage_.get(), plan.size);
    std::byte* const base = binding.storage_.get();
    auto array = [base](std::size_t offset, std::size_t count, auto* type) {
        using T = std::remove_pointer_t<decltype(type)>;
        return std::span<T>(reinterpret_cast<T*>(base + offset), count);
    };
    const auto cages = array(at_cages, cage_count, static_cast<BoundCage*>(nullptr));
    const auto carry_offsets_out =
        array(at_carry_offsets, cage_count + 1, static_cast<std::uint32_t*>(nullptr));
    const auto carry = array(at_carry, carry_total, static_cast<float*>(nullptr));
    const auto cage_rest = array(at_cage_rest, 3 * control_count, static_cast<float*>(nullptr));
    const auto chain_offsets_out =
        array(at_chain_offsets, cage_count + 1, static_cast<std::uint32_t*>(nullptr));
    const auto chain_controls_out =
        array(at_chain_controls, chain_controls.size(), static_cast<std::uint32_t*>(nullptr));
    const auto runs_out = array(at_runs, runs.size(), static_cast<Run*>(nullptr));
    const auto weights = array(at_weights, weight_floats, static_cast<float*>(nullptr));
    const auto block_offsets_out =
        array(at_block_offsets, block_count + 1, static_cast<std::uint32_t*>(nullptr));
    const auto block_slots_out =
        array(at_block_slots, block_count, static_cast<std::uint32_t*>(nullptr));
    const auto fans = array(at_fans, fan_entry_count, static_cast<std::uint32_t*>(nullptr));
    const auto normals_out =
        array(at_normals, 3 * lanes * block_count, static_cast<float*>(nullptr));
    const auto reach_out = array(at_reach, block_count, static_cast<std::uint32_t*>(nullptr));

    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        cages[c] = {cage.first_vertex, cage.vertex_count, cage.parent, cage.branch, level[c]};
    }
    std::copy(carry_offsets.begin(), carry_offsets.end(), carry_offsets_out.begin());
    std::copy(rig.rest_vertices.begin(), rig.rest_vertices.end(), cage_rest.begin());
    std::copy(chain_offsets.begin(), chain_offsets.end(), chain_offsets_out.begin());
    std::copy(chain_controls.begin(), chain_controls.end(), chain_controls_out.begin());
    std::copy(runs.begin(), runs.end(), runs_out.begin());
    std::copy(block_offsets.begin(), block_offsets.end(), block_offsets_out.begin());
    std::copy(block_slots.begin(), block_slots.end(), block_slots_out.begin());
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t block = 0; block < block_count; ++block) {
        const std::uint32_t* from = block_slots[block] & detail::stencil_block_bit
                                        ? stencil_entries.data() + 4 * lanes * block
                                        : general.data() + general_offsets[block];
        std::uint32_t* to = fans.data() + block_offsets[block];
        const std::uint32_t slots = block_slots[block] & detail::block_slot_mask;
        if (block_slots[block] & detail::uniform_block_bit) {
            for (std::uint32_t j = 0; j < slots; ++j)
                to[j] = detail::uniform_entry(from[std::size_t(j) * lanes], block * lanes);
        } else {
            std::copy_n(from, std::size_t{slots} * lanes, to);
        }
        std::copy_n(coordinates.data() + 3 * lanes * block, 3 * lanes,
                    normals_out.data() + 3 * lanes * block);
        std::size_t lo, hi;
        detail::block_reach(to, block_slots[block], block * lanes, vertex_count, lo, hi);
        const std::size_t chunk_first =
            block / detail::deform_chunk_blocks * detail::deform_chunk_blocks * lanes;
        const std::size_t chunk_end =
            std::min(vertex_count, chunk_first + detail::deform_chunk_blocks * lanes);
        reach_out[block] = lo >= chunk_first && hi < chunk_end
                               ? static_cast<std::uint32_t>(hi - block * lanes)
                               : detail::foreign_reach;
    }

    // ---- Carrying weights M_c: rest MVC of each child cage's vertices in its parent, in
    // double (they are few, and every mesh vertex below inherits their error).
    std::vector<std::vector<double>> carry_double(cage_count);
    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        if (cage.parent == Cage::no_parent) continue;
        const std::span<const float> child = rig.cage_vertices(c);
        const std::span<const float> parent = rig.cage_vertices(std::size_t(cage.parent));
        const std::vector<double> child_d(child.begin(), child.end());
        const std::vector<double> parent_d(parent.begin(), parent.end());
        carry_double[c].resize(carry_offsets[c + 1] - carry_offsets[c]);
        // A few dozen points: one thread beats waking a team.
        mean_value_coordinates(child_d, parent_d, rig.cages[cage.parent].triangles, carry_double[c],
                               1);
        std::copy(carry_double[c].begin(), carry_double[c].end(), carry.begin() + carry_offsets[c]);
    }

    // ---- Where each vertex's weight rows go: row k of vertex v is weights[slot[v] + k·lanes].
    // Written in parallel, so the threads also share the first touch of the big array.
    Scratch<std::uint32_t> slot(vertex_count);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t v = 0; v < vertex_count; ++v) {
        const Run& run = runs[vertex_run[v]];
        const std::size_t rows = chain_width(run.chain) + 3;
        const std::size_t i = v - run.first_vertex;
        const std::size_t at = run.weight_offset + (i / lanes) * rows * lanes + i % lanes;
        slot[v] = static_cast<std::uint32_t>(at);
        // A block's first vertex clears the block: padding lanes must read zero.
        if (i % lanes == 0) std::fill_n(weights.begin() + std::ptrdiff_t(at), rows * lanes, 0.0f);
    }
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t v = 0; v < vertex_count; ++v) {
        const std::size_t width = chain_width(runs[vertex_run[v]].chain);
        for (std::size_t axis = 0; axis < 3; ++axis)
            weights[slot[v] + (width + axis) * lanes] = mesh.positions[v][int(axis)];
    }

    // ---- Mean value coordinates per chain, folded: the vertices of one chain share the cages.
    std::vector<std::uint32_t> chain_vertex_offsets(cage_count + 1, 0);
    for (std::uint32_t chain : vertex_chain)
        if (chain != Binding::no_chain) ++chain_vertex_offsets[chain + 1];
    for (std::size_t c = 0; c < cage_count; ++c)
        chain_vertex_offsets[c + 1] += chain_vertex_offsets[c];
    Scratch<std::uint32_t> chain_vertices(chain_vertex_offsets[cage_count]);
    {
        std::vector<std::uint32_t> cursor(chain_vertex_offsets.begin(),
                                          chain_vertex_offsets.end() - 1);
        for (std::size_t v = 0; v < vertex_count; ++v)
            if (vertex_chain[v] != Binding::no_chain)
                chain_vertices[cursor[vertex_chain[v]]++] = std::uint32_t(v);
    }
    // Scratch for the largest chain: its points and one weight matrix per level.
    std::size_t most_members = 0, most_cage_vertices = 0, longest_chain = 0;
    for (std::size_t c = 0; c < cage_count; ++c) {
        most_members = std::max<std::size_t>(most_members,
                                             chain_vertex_offsets[c + 1] - chain_vertex_offsets[c]);
        most_cage_vertices = std::max<std::size_t>(most_cage_vertices, rig.cages[c].vertex_count);
        longest_chain =
            std::max<std::size_t>(longest_chain, chain_cage_offsets[c + 1] - chain_cage_offsets[c]);
    }
    Scratch<float> points(3 * most_members);
    std::vector<Scratch<float>> level_weights;
    for (std::size_t l = 0; l < longest_chain; ++l)
        level_weights.emplace_back(most_members * most_cage_vertices);
    for (std::size_t c = 0; c < cage_count; ++c) {
        const std::size_t first = chain_vertex_offsets[c];
        const std::size_t count = chain_vertex_offsets[c + 1] - first;
        if (count == 0) continue;
        const std::span<const std::uint32_t> members(chain_vertices.data() + first, count);
        const std::span<const std::uint32_t> chain(
            chain_cages.data() + chain_cage_offsets[c],
            chain_cage_offsets[c + 1] - chain_cage_offsets[c]);
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t i = 0; i < count; ++i)
            for (int axis = 0; axis < 3; ++axis)
                points[3 * i + std::size_t(axis)] = mesh.positions[members[i]][axis];
        std::vector<std::size_t> row_offset(chain.size() + 1, 0);
        for (std::size_t l = 0; l < chain.size(); ++l) {
            const Cage& cage = rig.cages[chain[l]];
            mean_value_coordinates({points.data(), 3 * count}, rig.cage_vertices(chain[l]),
                                   cage.triangles,
                                   {level_weights[l].data(), count * cage.vertex_count}, threads);
            row_offset[l + 1] = row_offset[l] + cage.vertex_count;
        }
        // A bounding sphere of each level's junction (collar included), to skip the far points.
        std::vector<glm::dvec3> junction_centre(chain.size());
        std::vector<double> junction_reach(chain.size(), -1.0);
        for (std::size_t l = 0; l < chain.size(); ++l) {
            const std::vector<SkeletonPoint>& junction = rig.cages[chain[l]].junction;
            if (junction.empty() || seam_width <= 0.0f) continue;
            glm::dvec3 centre(0.0);
            for (const SkeletonPoint& q : junction)
                centre += glm::dvec3(q.position) / double(junction.size());
            double reach = 0.0;
            for (const SkeletonPoint& q : junction)
                reach = std::max(reach, glm::distance(centre, glm::dvec3(q.position)) +
                                            (1.0 + double(seam_width)) * double(q.radius));
            junction_centre[l] = centre;
            junction_reach[l] = reach;
        }

        // W's block for level l: y_l = α_l m_l + M_{l+1}ᵀ y_{l+1}, from the deepest level up
        // (Horner's scheme for Σ_{j ≥ l} α_j m_j M_j M_{j−1} … M_{l+1}).
#pragma omp parallel num_threads(threads)
        {
            std::vector<double> y, z, alpha(chain.size());
#pragma omp for schedule(static)
            for (std::size_t i = 0; i < count; ++i) {
                float* out = weights.data() + slot[members[i]];
                // The shares α of the levels: at each level boundary l the blend is w, raised
                // toward 1 (the parent's deformation) in level l's seam collar; a root cage with
                // a junction (a branch rig) blends toward the unbound parent, which stays.
                const glm::dvec3 p(mesh.positions[members[i]]);
                auto proximity = [&](std::size_t l) {
                    if (junction_reach[l] < 0.0 ||
                        glm::distance(p, junction_centre[l]) > junction_reach[l])
                        return 0.0;
                    return seam_proximity(rig.cages[chain[l]].junction, p, double(seam_width));
                };
                double moving = 1.0 - proximity(0);
                for (std::size_t l = 0; l + 1 < chain.size(); ++l) {
                    const double omega = double(w) + (1.0 - double(w)) * proximity(l + 1);
                    alpha[l] = moving * omega;
                    moving *= 1.0 - omega;
                }
                alpha[chain.size() - 1] = moving;
                for (std::size_t l = chain.size(); l-- > 0;) {
                    const std::size_t n = rig.cages[chain[l]].vertex_count;
                    const float* m = level_weights[l].data() + i * n;
                    z.assign(n, 0.0);
                    for (std::size_t j = 0; j < n; ++j)
                        z[j] = alpha[l] * double(m[j]);
                    if (l + 1 < chain.size()) {
                        const std::vector<double>& carry_l = carry_double[chain[l + 1]];
                        const std::size_t child_n = y.size();
                        for (std::size_t k = 0; k < child_n; ++k)
                            for (std::size_t j = 0; j < n; ++j)
                                z[j] += carry_l[k * n + j] * y[k];
                    }
                    for (std::size_t j = 0; j < n; ++j)
                        out[(row_offset[l] + j) * lanes] = static_cast<float>(z[j]);
                    std::swap(y, z);
                }
            }
        }
    }

    binding.vertex_count_ = vertex_count;
    binding.max_weights_ = max_weights;
    binding.global_weight_ = w;
    binding.cages_ = cages;
    binding.carry_offsets_ = carry_offsets_out;
    binding.carry_weights_ = carry;
    binding.cage_rest_ = cage_rest;
    binding.chain_offsets_ = chain_offsets_out;
    binding.chain_controls_ = chain_controls_out;
    binding.runs_ = runs_out;
    binding.weights_ = weights;
    binding.normal_block_offsets_ = block_offsets_out;
    binding.normal_block_slots_ = block_slots_out;
    binding.fan_entries_ = fans;
    binding.normal_coordinates_ = normals_out;
    binding.normal_block_reach_ = reach_out;
    return binding;
}

Result<Binding> build_binding(const Mesh& mesh, const CageRig& rig, const BindOptions& options) {
    return BindingBuilder::build(mesh, rig, options);
}

std::size_t Binding::vertex_weights(std::uint32_t vertex, std::span<std::uint32_t> controls,
                                    std::span<float> weights) const {
    assert(vertex < vertex_count_);
    assert(controls.size() >= max_weights_ && weights.size() >= max_weights_);
    const auto run =
        std::upper_bound(runs_.begin(), runs_.end(), vertex,
                         [](std::uint32_t v, const Run& r) { return v < r.first_vertex; }) -
        1;
    if (run->chain == no_chain) return 0;
    const std::uint32_t first = chain_offsets_[run->chain];
    const std::size_t width = chain_offsets_[run->chain + 1] - first;
    const std::size_t i = vertex - run->first_vertex;
    const float* block = weights_.data() + run->weight_offset + (i / lanes) * (width + 3) * lanes;
    for (std::size_t k = 0; k < width; ++k) {
        controls[k] = chain_controls_[first + k];
        weights[k] = block[k * lanes + i % lanes];
    }
    return width;
}

void Binding::rest_position(std::uint32_t vertex, std::span<float, 3> position) const {
    assert(vertex < vertex_count_);
    const auto run =
        std::upper_bound(runs_.begin(), runs_.end(), vertex,
                         [](std::uint32_t v, const Run& r) { return v < r.first_vertex; }) -
        1;
    const std::size_t width =
        run->chain == no_chain ? 0 : chain_offsets_[run->chain + 1] - chain_offsets_[run->chain];
    const std::size_t i = vertex - run->first_vertex;
    const float* block = weights_.data() + run->weight_offset + (i / lanes) * (width + 3) * lanes;
    for (std::size_t axis = 0; axis < 3; ++axis)
        position[axis] = block[(width + axis) * lanes + i % lanes];
}

std::size_t Binding::frame_traffic_bytes(bool with_normals) const {
    std::size_t bytes = runs_.size_bytes() + chain_controls_.size_bytes() +
                        chain_offsets_.size_bytes() + weights_.size_bytes() +
                        cage_rest_.size_bytes() /* the controls, same size */ +
                        3 * sizeof(float) * vertex_count_ /* positions written */;
    if (with_normals)
        bytes += normal_block_offsets_.size_bytes() + normal_block_slots_.size_bytes() +
                 fan_entries_.size_bytes() + normal_coordinates_.size_bytes() +
                 normal_block_reach_.size_bytes() + 3 * sizeof(float) * vertex_count_;
    return bytes;
}

void cage_positions_from_controls(const Binding& binding, std::span<const float> controls,
                                  std::span<float> cage_positions) {
    const std::size_t floats = 3 * binding.control_count();
    assert(controls.size() == floats && cage_positions.size() == floats);
    const std::span<const BoundCage> cages = binding.cages();
    // First the applied displacements D_c = d_c + M_c D_parent (parents are done first), then
    // the rest positions added.
    for (std::size_t c = 0; c < cages.size(); ++c) {
        const BoundCage& cage = cages[c];
        float* out = cage_positions.data() + 3 * std::size_t{cage.first_control};
        const float* own = controls.data() + 3 * std::size_t{cage.first_control};
        if (cage.parent < 0) {
            std::copy_n(own, 3 * std::size_t{cage.vertex_count}, out);
            continue;
        }
        const BoundCage& parent = cages[cage.parent];
        const float* parent_d = cage_positions.data() + 3 * std::size_t{parent.first_control};
        const std::span<const float> m = binding.carry_weights(c);
        for (std::size_t k = 0; k < cage.vertex_count; ++k) {
            double d[3] = {own[3 * k], own[3 * k + 1], own[3 * k + 2]};
            for (std::size_t j = 0; j < parent.vertex_count; ++j)
                for (int axis = 0; axis < 3; ++axis)
                    d[axis] += double(m[k * parent.vertex_count + j]) * parent_d[3 * j + axis];
            for (int axis = 0; axis < 3; ++axis)
                out[3 * k + axis] = static_cast<float>(d[axis]);
        }
    }
    const std::span<const float> rest = binding.cage_rest_positions();
    for (std::size_t i = 0; i < floats; ++i)
        cage_positions[i] += rest[i];
}

void controls_from_cage_positions(const Binding& binding, std::span<const float> cage_positions,
                                  std::span<float> controls) {
    [[maybe_unused]] const std::size_t floats = 3 * binding.control_count();
    assert(controls.size() == floats && cage_positions.size() == floats);
    const std::span<const BoundCage> cages = binding.cages();
    const std::span<const float> rest = binding.cage_rest_positions();
    for (std::size_t c = 0; c < cages.size(); ++c) {
        const BoundCage& cage = cages[c];
        const std::size_t at = 3 * std::size_t{cage.first_control};
        for (std::size_t k = 0; k < cage.vertex_count; ++k) {
            double d[3];
            for (std::size_t axis = 0; axis < 3; ++axis)
                d[axis] =
                    double(cage_positions[at + 3 * k + axis]) - double(rest[at + 3 * k + axis]);
            if (cage.parent >= 0) {
                const BoundCage& parent = cages[cage.parent];
                const std::size_t parent_at = 3 * std::size_t{parent.first_control};
                const std::span<const float> m = binding.carry_weights(c);
                for (std::size_t j = 0; j < parent.vertex_count; ++j)
                    for (std::size_t axis = 0; axis < 3; ++axis)
                        d[axis] -= double(m[k * parent.vertex_count + j]) *
                                   (double(cage_positions[parent_at + 3 * j + axis]) -
                                    double(rest[parent_at + 3 * j + axis]));
            }
            for (std::size_t axis = 0; axis < 3; ++axis)
                controls[at + 3 * k + axis] = static_cast<float>(d[axis]);
        }
    }
}

}  // namespace treecage
