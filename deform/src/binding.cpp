#include "treecage/deform/binding.hpp"

#include <omp.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <new>
#include <sstream>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include <glm/geometric.hpp>

#include "detail/normal_groups.hpp"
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
// The step of the central differences for the weights' gradients, relative to the smallest cage
// of a chain (its bounding-box diagonal).
constexpr double gradient_step = 2e-3;
// A block whose vertices lie farther than this × the chain's smallest cage from their centroid
// gets a gradient per vertex (a fine block, see normal_groups.hpp).
constexpr double wide_block = 0.02;
static_assert(lanes == detail::block_lanes);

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
    // Vertex indices, and three times them, are kept in 31 bits.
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
    std::size_t weight_floats = 0, block_total = 0;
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
                        std::uint32_t(weight_floats), std::uint32_t(block_total)});
        // Blocks aligned to the vertex index: the first may start before the run.
        const std::size_t blocks = (v % lanes + (end - v) + lanes - 1) / lanes;
        weight_floats += blocks * lanes * rows;
        block_total += blocks;
        v = end;
    }
    if (weight_floats > std::numeric_limits<std::uint32_t>::max())
        return error("the packed weights would exceed 2^32 floats; use fewer or smaller cages");

    // ---- Which blocks are fine (normal_groups.hpp): a vertex in a seam collar's blend (a level's
    // proximity strictly between 0 and 1, or different at two vertices of the block), or the
    // block's vertices farther than wide_block × the chain's smallest cage from their centroid.
    // A bounding sphere of each cage's junction (collar included), to skip the far points.
    std::vector<glm::dvec3> junction_centre(cage_count);
    std::vector<double> junction_reach(cage_count, -1.0);
    std::vector<double> smallest_cage(cage_count, std::numeric_limits<double>::max());
    for (std::size_t c = 0; c < cage_count; ++c) {
        const std::vector<SkeletonPoint>& junction = rig.cages[c].junction;
        if (!junction.empty() && seam_width > 0.0f) {
            glm::dvec3 centre(0.0);
            for (const SkeletonPoint& q : junction)
                centre += glm::dvec3(q.position) / double(junction.size());
            double reach = 0.0;
            for (const SkeletonPoint& q : junction)
                reach = std::max(reach, glm::distance(centre, glm::dvec3(q.position)) +
                                            (1.0 + double(seam_width)) * double(q.radius));
            junction_centre[c] = centre;
            junction_reach[c] = reach;
        }
        // The cage's size: its bounding-box diagonal; a chain's smallest, for the parent first.
        const std::span<const float> q = rig.cage_vertices(c);
        glm::dvec3 low(std::numeric_limits<double>::max()), high(-low);
        for (std::size_t k = 0; k < q.size(); k += 3) {
            const glm::dvec3 x(q[k], q[k + 1], q[k + 2]);
            low = glm::min(low, x);
            high = glm::max(high, x);
        }
        smallest_cage[c] = glm::length(high - low);
        if (rig.cages[c].parent != Cage::no_parent)
            smallest_cage[c] = std::min(smallest_cage[c], smallest_cage[rig.cages[c].parent]);
    }
    // The seam proximity of point p to cage c's junction (0 far away).
    const auto proximity_to = [&](std::uint32_t c, const glm::dvec3& p) {
        if (junction_reach[c] < 0.0 || glm::distance(p, junction_centre[c]) > junction_reach[c])
            return 0.0;
        return seam_proximity(rig.cages[c].junction, p, double(seam_width));
    };
    std::vector<std::uint8_t> fine(block_total, 0);
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
    for (std::size_t r = 0; r < runs.size(); ++r) {
        const Run& run = runs[r];
        if (run.chain == Binding::no_chain) continue;
        const std::span<const std::uint32_t> chain(
            chain_cages.data() + chain_cage_offsets[run.chain],
            chain_cage_offsets[run.chain + 1] - chain_cage_offsets[run.chain]);
        const std::size_t run_base = run.first_vertex - run.first_vertex % lanes;
        const std::size_t end = std::size_t{run.first_vertex} + run.vertex_count;
        for (std::size_t v0 = run_base; v0 < end; v0 += lanes) {
            const std::size_t from = std::max<std::size_t>(v0, run.first_vertex);
            const std::size_t to = std::min(v0 + lanes, end);
            glm::dvec3 centroid(0.0);
            for (std::size_t v = from; v < to; ++v)
                centroid += glm::dvec3(mesh.positions[v]);
            centroid /= double(to - from);
            double spread = 0.0;
            bool blended = false;
            for (std::size_t v = from; v < to; ++v) {
                const glm::dvec3 p(mesh.positions[v]);
                spread = std::max(spread, glm::distance(p, centroid));
                for (std::uint32_t c : chain) {
                    const double beta = proximity_to(c, p);
                    blended = blended || (beta > 0.0 && beta < 1.0) ||
                              beta != proximity_to(c, glm::dvec3(mesh.positions[from]));
                }
            }
            fine[run.first_block + (v0 - run_base) / lanes] =
                blended || spread > wide_block * smallest_cage[run.chain];
        }
    }
    // ---- The normal groups' layout: per run, its blocks in order; up to group_blocks
    // consecutive coarse blocks share a group, a fine block has one of its own.
    std::vector<std::uint32_t> block_entries(block_total);
    std::size_t normal_floats = 0;
    for (const Run& run : runs) {
        const std::size_t width = chain_width(run.chain);
        const std::size_t run_base = run.first_vertex - run.first_vertex % lanes;
        const std::size_t blocks =
            (std::size_t{run.first_vertex} + run.vertex_count - run_base + lanes - 1) / lanes;
        normal_floats = round_up(normal_floats, storage_alignment / sizeof(float));
        for (std::size_t b = 0; b < blocks;) {
            const std::size_t at = run.first_block + b;
            std::size_t count = 1;
            if (!fine[at])
                while (count < detail::group_blocks && b + count < blocks && !fine[at + count])
                    ++count;
            if (normal_floats / detail::group_offset_unit >
                (std::numeric_limits<std::uint32_t>::max() >> detail::entry_offset_shift))
                return error(
                    "the normals' data would exceed 2^31 floats; use fewer or smaller "
                    "cages");
            for (std::size_t i = 0; i < count; ++i)
                block_entries[at + i] = std::uint32_t(normal_floats / detail::group_offset_unit)
                                            << detail::entry_offset_shift |
                                        (fine[at] ? detail::fine_block_bit : std::uint32_t(i));
            normal_floats += detail::group_floats(width, count);
            b += count;
        }
    }

    // ---- Rest normals, unit: the mesh's; where it has none (or a zero one), the area-weighted
    // normal of the vertex's triangles; +Y for a vertex in no triangle (as compute_vertex_normals
    // does).
    Scratch<glm::vec3> rest_normals(vertex_count);
    {
        bool all_given = has_normals;
        for (std::size_t v = 0; v < vertex_count && all_given; ++v)
            all_given = glm::dot(mesh.normals[v], mesh.normals[v]) > 0.0f;
        std::vector<glm::dvec3> area_normals;
        if (!all_given) {
            area_normals.assign(vertex_count, glm::dvec3(0.0));
            for (std::size_t i = 0; i < mesh.indices.size(); i += 3) {
                const std::uint32_t a = mesh.indices[i], b = mesh.indices[i + 1],
                                    c = mesh.indices[i + 2];
                const glm::dvec3 pa(mesh.positions[a]);
                const glm::dvec3 n = glm::cross(glm::dvec3(mesh.positions[b]) - pa,
                                                glm::dvec3(mesh.positions[c]) - pa);
                for (std::uint32_t u : {a, b, c})
                    area_normals[u] += n;
            }
        }
        for (std::size_t v = 0; v < vertex_count; ++v) {
            const glm::vec3 given = has_normals ? mesh.normals[v] : glm::vec3(0.0f);
            const float given_length = glm::length(given);
            if (given_length > 0.0f) {
                rest_normals[v] = given / given_length;
            } else if (const double length =
                           area_normals.empty() ? 0.0 : glm::length(area_normals[v]);
                       length > 0.0) {
                rest_normals[v] = glm::vec3(area_normals[v] / length);
            } else {
                rest_normals[v] = glm::vec3(0.0f, 1.0f, 0.0f);
            }
        }
    }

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
    const std::size_t at_normal_groups = plan.add<float>(normal_floats, storage_alignment);
    const std::size_t at_normal_blocks = plan.add<std::uint32_t>(block_total, storage_alignment);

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
    const auto normal_groups = array(at_normal_groups, normal_floats, static_cast<float*>(nullptr));
    const auto normal_blocks =
        array(at_normal_blocks, block_total, static_cast<std::uint32_t*>(nullptr));

    for (std::size_t c = 0; c < cage_count; ++c) {
        const Cage& cage = rig.cages[c];
        cages[c] = {cage.first_vertex, cage.vertex_count, cage.parent, cage.branch, level[c]};
    }
    std::copy(carry_offsets.begin(), carry_offsets.end(), carry_offsets_out.begin());
    std::copy(rig.rest_vertices.begin(), rig.rest_vertices.end(), cage_rest.begin());
    std::copy(chain_offsets.begin(), chain_offsets.end(), chain_offsets_out.begin());
    std::copy(chain_controls.begin(), chain_controls.end(), chain_controls_out.begin());
    std::copy(runs.begin(), runs.end(), runs_out.begin());

    // ---- The normal groups: zeros (unused gradient lanes, normals of lanes outside the run),
    // then each vertex's rest normal in its block's rows. Run by run in parallel, which also
    // spreads the first touch of the memory.
    std::copy(block_entries.begin(), block_entries.end(), normal_blocks.begin());
    // A block's group, and the block's lane in it.
    const auto group_of = [&](const Run& run, std::size_t block) {
        const std::uint32_t entry = block_entries[run.first_block + block];
        return normal_groups.data() +
               std::size_t{entry >> detail::entry_offset_shift} * detail::group_offset_unit;
    };
    const auto lane_of = [&](const Run& run, std::size_t block) {
        return std::size_t{block_entries[run.first_block + block] & detail::entry_lane_mask};
    };
    std::fill(normal_groups.begin(), normal_groups.end(), 0.0f);
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
    for (std::size_t r = 0; r < runs.size(); ++r) {
        const Run& run = runs[r];
        const std::size_t width = chain_width(run.chain);
        const std::size_t run_base = run.first_vertex - run.first_vertex % lanes;
        for (std::size_t v = run.first_vertex; v < run.first_vertex + run.vertex_count; ++v) {
            const std::size_t block = (v - run_base) / lanes;
            float* const rest = group_of(run, block) + 3 * width * detail::group_blocks +
                                3 * lanes * lane_of(run, block) + (v - run_base) % lanes;
            for (int axis = 0; axis < 3; ++axis)
                rest[std::size_t(axis) * lanes] = rest_normals[v][axis];
        }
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
        const std::size_t i = v - (run.first_vertex - run.first_vertex % lanes);
        const std::size_t block_at = run.weight_offset + (i / lanes) * rows * lanes;
        slot[v] = static_cast<std::uint32_t>(block_at + i % lanes);
        // A block's first vertex clears the block: padding lanes must read zero.
        if (i % lanes == 0 || v == run.first_vertex)
            std::fill_n(weights.begin() + std::ptrdiff_t(block_at), rows * lanes, 0.0f);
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
        // The folded weights of the chain at a point p, from its MVC in each level's cage
        // (level_m(l): #C_l values): W's block for level l is y_l = α_l m_l + M_{l+1}ᵀ y_{l+1},
        // from the deepest level up (Horner's scheme for Σ_{j ≥ l} α_j m_j M_j M_{j−1} … M_{l+1}).
        // The shares α of the levels: at each level boundary l the blend is w, raised toward 1
        // (the parent's deformation) in level l's seam collar; a root cage with a junction (a
        // branch rig) blends toward the unbound parent, which stays. write(k, W_k) for each of
        // the chain's controls. y, z, alpha: the caller's scratch.
        const auto fold = [&](const glm::dvec3& p, const auto& level_m, std::vector<double>& y,
                              std::vector<double>& z, std::vector<double>& alpha,
                              const auto& write) {
            auto proximity = [&](std::size_t l) { return proximity_to(chain[l], p); };
            double moving = 1.0 - proximity(0);
            for (std::size_t l = 0; l + 1 < chain.size(); ++l) {
                const double omega = double(w) + (1.0 - double(w)) * proximity(l + 1);
                alpha[l] = moving * omega;
                moving *= 1.0 - omega;
            }
            alpha[chain.size() - 1] = moving;
            for (std::size_t l = chain.size(); l-- > 0;) {
                const std::size_t n = rig.cages[chain[l]].vertex_count;
                const auto* m = level_m(l);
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
                    write(row_offset[l] + j, z[j]);
                std::swap(y, z);
            }
        };
#pragma omp parallel num_threads(threads)
        {
            std::vector<double> y, z, alpha(chain.size());
#pragma omp for schedule(static)
            for (std::size_t i = 0; i < count; ++i) {
                float* out = weights.data() + slot[members[i]];
                const auto level_m = [&](std::size_t l) {
                    return level_weights[l].data() + i * rig.cages[chain[l]].vertex_count;
                };
                fold(glm::dvec3(mesh.positions[members[i]]), level_m, y, z, alpha,
                     [&](std::size_t k, double weight) {
                         out[k * lanes] = static_cast<float>(weight);
                     });
            }
        }

        // ---- The gradient of every folded weight at each block's centroid (the normals'
        // cofactor map, docs §6): central differences of the same fold, from the same (float)
        // MVC at p ± h along each axis, h = gradient_step × the chain's smallest cage. The
        // weights vary over the cages and the collar's blend over parent radii, both far more
        // than h (the differences' error goes with h²); the float weights' noise (~10⁻⁶ of the
        // largest) divided by 2h stays near 10⁻³ of a gradient. The step is the one the float
        // coordinates actually take.
        const double h = gradient_step * smallest_cage[c];
        std::vector<float*> sample_out;    // per sample: its lane of its group's gradient rows
        std::vector<float> sample_points;  // per sample: p + h, p − h along x, then y, then z
        const auto add_sample = [&](const glm::dvec3& p, float* out) {
            for (int axis = 0; axis < 3; ++axis)
                for (double step : {h, -h}) {
                    glm::dvec3 q = p;
                    q[axis] += step;
                    sample_points.insert(sample_points.end(), {float(q.x), float(q.y), float(q.z)});
                }
            sample_out.push_back(out);
        };
        for (const Run& run : runs) {
            if (run.chain != c) continue;
            const std::size_t run_base = run.first_vertex - run.first_vertex % lanes;
            const std::size_t end = std::size_t{run.first_vertex} + run.vertex_count;
            for (std::size_t v0 = run_base; v0 < end; v0 += lanes) {
                const std::size_t from = std::max<std::size_t>(v0, run.first_vertex);
                const std::size_t to = std::min(v0 + lanes, end);
                const std::size_t block = (v0 - run_base) / lanes;
                float* const group = group_of(run, block);
                if (fine[run.first_block + block]) {
                    // A fine block: a sample at each vertex, its lane.
                    for (std::size_t v = from; v < to; ++v)
                        add_sample(glm::dvec3(mesh.positions[v]), group + (v - v0));
                    continue;
                }
                glm::dvec3 centroid(0.0);
                for (std::size_t v = from; v < to; ++v)
                    centroid += glm::dvec3(mesh.positions[v]);
                add_sample(centroid / double(to - from), group + lane_of(run, block));
            }
        }
        const std::size_t sample_count = sample_out.size();
        std::vector<std::vector<float>> sample_weights(chain.size());
        for (std::size_t l = 0; l < chain.size(); ++l) {
            const Cage& cage = rig.cages[chain[l]];
            sample_weights[l].resize(6 * sample_count * cage.vertex_count);
            mean_value_coordinates(sample_points, rig.cage_vertices(chain[l]), cage.triangles,
                                   sample_weights[l], threads);
        }
        const std::size_t width = row_offset[chain.size()];
#pragma omp parallel num_threads(threads)
        {
            std::vector<double> y, z, alpha(chain.size()), plus(width);
#pragma omp for schedule(static)
            for (std::size_t s = 0; s < sample_count; ++s)
                for (std::size_t axis = 0; axis < 3; ++axis) {
                    const std::size_t point = 6 * s + 2 * axis;  // p + h; p − h is next
                    const double step = double(sample_points[3 * point + axis]) -
                                        double(sample_points[3 * (point + 1) + axis]);
                    // Row 3k + axis of the sample's lane: ∂W_k/∂axis.
                    float* const out = sample_out[s] + axis * detail::group_blocks;
                    for (std::size_t side = 0; side < 2; ++side) {
                        const std::size_t at = point + side;
                        const auto level_m = [&](std::size_t l) {
                            return sample_weights[l].data() + at * rig.cages[chain[l]].vertex_count;
                        };
                        const glm::dvec3 p(sample_points[3 * at], sample_points[3 * at + 1],
                                           sample_points[3 * at + 2]);
                        fold(p, level_m, y, z, alpha, [&](std::size_t k, double weight) {
                            if (side == 0)
                                plus[k] = weight;
                            else
                                out[3 * k * detail::group_blocks] =
                                    step > 0.0 ? static_cast<float>((plus[k] - weight) / step)
                                               : 0.0f;  // coordinates too large to step
                        });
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
    binding.normal_groups_ = normal_groups;
    binding.normal_blocks_ = normal_blocks;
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
    const std::size_t i = vertex - (run->first_vertex - run->first_vertex % lanes);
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
    const std::size_t i = vertex - (run->first_vertex - run->first_vertex % lanes);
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
        bytes += normal_groups_.size_bytes() + normal_blocks_.size_bytes() +
                 3 * sizeof(float) * vertex_count_;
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
