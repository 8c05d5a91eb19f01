// The generator's mesh stage: tube rings around each skeleton and leaf cards. The detail value
// enters only here, and only as counts (ring sides, rings, leaf rows); positions on the tree
// come from the structure, so a finer mesh is the same tree sampled more densely.

#include <algorithm>
#include <cassert>
#include <cmath>
#include <map>

#include "generator_internal.hpp"

namespace treecage::generator_detail {
namespace {

// Ring sides = detail · 50 · √(base radius in m): 20 on a 16 cm trunk, 3 on a 3 mm twig.
constexpr double sides_per_sqrt_metre = 50.0;
constexpr int max_sides = 1024;
// Rings = 1 + detail · BranchLevel::segments (the skeleton may have more points: it bends).
constexpr int max_rings = 16384;
// A child's tube starts this far inside its parent, as a fraction that keeps every vertex of
// the sunk ring within the parent's polygon (whose flats are at r·cos(π/sides)).
constexpr double parent_inner_fraction = 0.85;
// Leaf shape in the blade's frame: the halves rise by `fold` of the half-width (a V along the
// midrib) and the tip curls down by `curl` of the length.
constexpr double leaf_fold = 0.25;
constexpr double leaf_curl = 0.12;

struct TubeLayout {
    int sides = 3;
    int rings = 2;          ///< along the skeleton, base to tip
    bool sunk = false;      ///< one more ring inside the parent (every branch but the trunk)
    bool base_cap = false;  ///< a flat cap at the base (the trunk, on the ground)
    std::size_t vertices() const {
        return static_cast<std::size_t>(rings + (sunk ? 1 : 0)) * (sides + 1) + 1 +
               (base_cap ? static_cast<std::size_t>(sides) + 2 : 0);
    }
    std::size_t indices() const {
        return static_cast<std::size_t>(rings - 1 + (sunk ? 1 : 0)) * sides * 6 +
               static_cast<std::size_t>(sides) * 3 * (base_cap ? 2 : 1);
    }
};

int round_to_int(double x) {
    return static_cast<int>(std::floor(x + 0.5));
}

TubeLayout tube_layout(const BranchPlan& branch, double detail) {
    TubeLayout layout;
    const double radius = branch.samples.front().radius;
    layout.sides =
        std::clamp(round_to_int(detail * sides_per_sqrt_metre * std::sqrt(radius)), 3, max_sides);
    layout.rings = 1 + std::clamp(round_to_int(detail * branch.segments), 1, max_rings);
    layout.sunk = branch.parent >= 0;
    layout.base_cap = branch.parent < 0;
    return layout;
}

/// A leaf card's tessellation: base vertex, `rows` rows of `columns` vertices (the two edges,
/// and the midrib when 3), tip vertex. At the coarsest, 4 vertices and 2 triangles.
struct LeafLayout {
    int rows = 1;
    int columns = 2;
    std::size_t vertices() const { return static_cast<std::size_t>(2 + rows * columns); }
    std::size_t indices() const { return static_cast<std::size_t>(6 * rows * (columns - 1)); }
};

LeafLayout leaf_layout(double detail) {
    LeafLayout layout;
    layout.columns = detail >= 1.0 ? 3 : 2;
    layout.rows = std::max(1, round_to_int(detail * 1.2));
    return layout;
}

/// A leaf card's mesh in the blade's frame (x along, y to the side, z up), shared by every leaf.
struct LeafTemplate {
    int rows = 1;
    int columns = 2;
    std::vector<Vec3> positions;
    std::vector<Vec3> normals;
    std::vector<glm::vec2> uvs;
    std::vector<std::uint32_t> indices;  ///< local, counter-clockwise seen from +z
};

LeafTemplate leaf_template(double detail, const TreeParameters& p) {
    LeafTemplate t;
    const LeafLayout layout = leaf_layout(detail);
    t.columns = layout.columns;
    t.rows = layout.rows;
    const double len = p.leaf_length, width = p.leaf_width;
    auto vertex = [&](double a, double b) {
        // Ovate outline: widest at 40 % of the length, zero at base and tip.
        const double w = a * (1.0 - a) * (1.6 - a) / 0.288;
        const double half = 0.5 * w * width;
        t.positions.push_back(
            {a * len, b * half, leaf_fold * std::abs(b) * half - leaf_curl * a * a * len});
        t.uvs.push_back({static_cast<float>(0.5 + 0.5 * b * w), static_cast<float>(a)});
    };
    vertex(0.0, 0.0);
    for (int i = 1; i <= t.rows; ++i) {
        const double a = static_cast<double>(i) / (t.rows + 1);
        for (int c = 0; c < t.columns; ++c)
            vertex(a, -1.0 + 2.0 * c / (t.columns - 1));
    }
    vertex(1.0, 0.0);

    const auto cols = static_cast<std::uint32_t>(t.columns);
    const auto tip = static_cast<std::uint32_t>(t.positions.size() - 1);
    auto at = [&](int row, std::uint32_t c) {
        return 1 + static_cast<std::uint32_t>(row - 1) * cols + c;
    };
    // Column c is at smaller y than c + 1, row i nearer the base than i + 1.
    for (std::uint32_t c = 0; c + 1 < cols; ++c) {
        t.indices.insert(t.indices.end(), {0u, at(1, c), at(1, c + 1)});
        for (int i = 1; i < t.rows; ++i)
            t.indices.insert(t.indices.end(), {at(i, c), at(i + 1, c + 1), at(i, c + 1),  //
                                               at(i, c), at(i + 1, c), at(i + 1, c + 1)});
        t.indices.insert(t.indices.end(), {at(t.rows, c), tip, at(t.rows, c + 1)});
    }

    // Area-weighted vertex normals of the card itself (its upper side is +z).
    t.normals.assign(t.positions.size(), Vec3{});
    for (std::size_t k = 0; k < t.indices.size(); k += 3) {
        const Vec3 a = t.positions[t.indices[k]], b = t.positions[t.indices[k + 1]],
                   c = t.positions[t.indices[k + 2]];
        const Vec3 n = cross(b - a, c - a);
        for (int j = 0; j < 3; ++j)
            t.normals[t.indices[k + j]] = t.normals[t.indices[k + j]] + n;
    }
    for (Vec3& n : t.normals)
        n = normalize_or(n, {0.0, 0.0, 1.0});
    return t;
}

/// Cosines and sines of 2πq/sides, q = 0..sides, the last equal to the first (the UV seam).
const std::vector<std::pair<double, double>>& ring_table(
    std::map<int, std::vector<std::pair<double, double>>>& cache, int sides) {
    auto [it, inserted] = cache.try_emplace(sides);
    if (inserted) {
        it->second.resize(static_cast<std::size_t>(sides) + 1);
        for (int q = 0; q < sides; ++q) {
            const double angle = 2.0 * pi * q / sides;
            it->second[static_cast<std::size_t>(q)] = {det_cos(angle), det_sin(angle)};
        }
        it->second[static_cast<std::size_t>(sides)] = it->second[0];
    }
    return it->second;
}

glm::vec3 to_float(Vec3 v) {
    return {static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z)};
}

/// Appends vertices and triangles to preallocated mesh arrays.
class MeshWriter {
public:
    explicit MeshWriter(Mesh& mesh) : mesh_(mesh) {}

    std::uint32_t vertex_index() const { return static_cast<std::uint32_t>(v_); }
    std::size_t vertices_written() const { return v_; }
    std::size_t indices_written() const { return i_; }

    void vertex(Vec3 position, Vec3 normal, glm::vec2 uv, std::uint32_t branch, Material material) {
        mesh_.positions[v_] = to_float(position);
        mesh_.normals[v_] = to_float(normal);
        mesh_.uvs[v_] = uv;
        mesh_.branch_ids[v_] = branch;
        mesh_.materials[v_] = material;
        ++v_;
    }
    void triangle(std::uint32_t a, std::uint32_t b, std::uint32_t c) {
        mesh_.indices[i_++] = a;
        mesh_.indices[i_++] = b;
        mesh_.indices[i_++] = c;
    }

private:
    Mesh& mesh_;
    std::size_t v_ = 0;
    std::size_t i_ = 0;
};

/// How far back along its own axis a child's tube starts so that its first ring lies inside
/// the parent: far enough that no ring vertex reaches parent_inner_fraction of the parent's
/// radius from the parent's axis, never past that axis.
double sink_depth(const BranchPlan& branch, const BranchPlan& parent) {
    const Node& node = parent.nodes[static_cast<std::size_t>(branch.parent_node)];
    const double rp = parent.samples[static_cast<std::size_t>(node.sample)].radius;
    const double rc = branch.samples.front().radius;
    const double sin_angle = std::max(det_sin(branch.angle), 0.17);
    const double cos_angle = det_cos(branch.angle);
    const double inner = parent_inner_fraction * rp;
    const double in_plane = (rp - inner + rc * std::abs(cos_angle)) / sin_angle;
    const double across =
        rc < inner ? (rp - std::sqrt(inner * inner - rc * rc)) / sin_angle : rp / sin_angle;
    return std::min(std::max(in_plane, across), rp / sin_angle);
}

void write_tube(MeshWriter& out, const Structure& structure, std::uint32_t id,
                const TubeLayout& layout, const std::vector<std::pair<double, double>>& table) {
    const BranchPlan& branch = structure.branches[id];
    const std::vector<Sample>& samples = branch.samples;
    const double L = samples.back().s;
    const double v_scale = 1.0 / (2.0 * pi * samples.front().radius);
    const int sides = layout.sides;

    auto ring = [&](Vec3 centre, Vec3 tangent, Vec3 normal, double radius, double slope, double s) {
        const Vec3 binormal = cross(tangent, normal);
        const auto v = static_cast<float>(s * v_scale);
        for (int q = 0; q <= sides; ++q) {
            const auto [c, sn] = table[static_cast<std::size_t>(q)];
            const Vec3 radial = c * normal + sn * binormal;
            out.vertex(centre + radius * radial, normalize_or(radial - slope * tangent, radial),
                       {static_cast<float>(q) / static_cast<float>(sides), v}, id, Material::bark);
        }
    };

    const std::uint32_t first = out.vertex_index();
    if (layout.sunk) {
        const BranchPlan& parent = structure.branches[static_cast<std::size_t>(branch.parent)];
        const double depth = sink_depth(branch, parent);
        const Sample& base = samples.front();
        ring(base.position - depth * base.tangent, base.tangent, base.normal, base.radius, 0.0,
             -depth);
    }
    std::size_t segment = 0;
    for (int j = 0; j < layout.rings; ++j) {
        const double s = j + 1 == layout.rings ? L : L * j / (layout.rings - 1);
        const Sample at = sample_at(samples, s, segment);
        const Sample& a = samples[segment];
        const Sample& b = samples[segment + 1];
        ring(at.position, at.tangent, at.normal, at.radius, (b.radius - a.radius) / (b.s - a.s), s);
    }
    const int ring_count = layout.rings + (layout.sunk ? 1 : 0);
    const auto stride = static_cast<std::uint32_t>(sides + 1);
    for (int r = 0; r + 1 < ring_count; ++r) {
        const std::uint32_t lo = first + static_cast<std::uint32_t>(r) * stride, hi = lo + stride;
        for (std::uint32_t q = 0; q < static_cast<std::uint32_t>(sides); ++q) {
            out.triangle(lo + q, lo + q + 1, hi + q + 1);
            out.triangle(lo + q, hi + q + 1, hi + q);
        }
    }

    // Tip: a low dome, one vertex half a radius beyond the last ring.
    const Sample& tip = samples.back();
    const std::uint32_t last_ring = first + static_cast<std::uint32_t>(ring_count - 1) * stride;
    const std::uint32_t tip_vertex = out.vertex_index();
    out.vertex(tip.position + 0.5 * tip.radius * tip.tangent, tip.tangent,
               {0.5f, static_cast<float>((L + 0.5 * tip.radius) * v_scale)}, id, Material::bark);
    for (std::uint32_t q = 0; q < static_cast<std::uint32_t>(sides); ++q)
        out.triangle(tip_vertex, last_ring + q, last_ring + q + 1);

    // The trunk's base: a flat cap with its own vertices, so that it shades flat.
    if (layout.base_cap) {
        const Sample& base = samples.front();
        const Vec3 down = -base.tangent;
        const Vec3 binormal = cross(base.tangent, base.normal);
        const std::uint32_t centre = out.vertex_index();
        out.vertex(base.position, down, {0.5f, 0.5f}, id, Material::bark);
        for (int q = 0; q <= sides; ++q) {
            const auto [c, sn] = table[static_cast<std::size_t>(q)];
            out.vertex(base.position + base.radius * (c * base.normal + sn * binormal), down,
                       {static_cast<float>(0.5 + 0.5 * c), static_cast<float>(0.5 + 0.5 * sn)}, id,
                       Material::bark);
        }
        for (std::uint32_t q = 0; q < static_cast<std::uint32_t>(sides); ++q)
            out.triangle(centre, centre + q + 2, centre + q + 1);
    }
}

void write_leaves(MeshWriter& out, const BranchPlan& twig, std::uint32_t id,
                  const LeafTemplate& t) {
    for (const Leaf& leaf : twig.leaves) {
        const Vec3 side = cross(leaf.up, leaf.along);  // (along, side, up) is right-handed
        const std::uint32_t first = out.vertex_index();
        for (std::size_t k = 0; k < t.positions.size(); ++k) {
            const Vec3 p = t.positions[k], n = t.normals[k];
            out.vertex(leaf.blade_base + p.x * leaf.along + p.y * side + p.z * leaf.up,
                       normalize_or(n.x * leaf.along + n.y * side + n.z * leaf.up, leaf.up),
                       t.uvs[k], id, Material::leaf);
        }
        for (std::size_t k = 0; k < t.indices.size(); k += 3)
            out.triangle(first + t.indices[k], first + t.indices[k + 1], first + t.indices[k + 2]);
    }
}

}  // namespace

MeshCounts count_mesh(const Structure& structure, float detail) {
    MeshCounts counts;
    const double d = detail;
    std::size_t leaves = 0;
    for (const BranchPlan& branch : structure.branches) {
        const TubeLayout layout = tube_layout(branch, d);
        counts.vertices += layout.vertices();
        counts.indices += layout.indices();
        leaves += branch.leaves.size();
    }
    const LeafLayout leaf = leaf_layout(d);
    counts.vertices += leaves * leaf.vertices();
    counts.indices += leaves * leaf.indices();
    return counts;
}

TreeModel build_model(const Structure& structure, const TreeParameters& parameters, float detail) {
    const double d = detail;
    const MeshCounts counts = count_mesh(structure, detail);
    TreeModel model;
    Mesh& mesh = model.mesh;
    mesh.positions.resize(counts.vertices);
    mesh.normals.resize(counts.vertices);
    mesh.uvs.resize(counts.vertices);
    mesh.branch_ids.resize(counts.vertices);
    mesh.materials.resize(counts.vertices);
    mesh.indices.resize(counts.indices);

    const LeafTemplate leaf = leaf_template(d, parameters);
    std::map<int, std::vector<std::pair<double, double>>> tables;
    MeshWriter out(mesh);
    model.branches.reserve(structure.branches.size());
    for (std::uint32_t id = 0; id < structure.branches.size(); ++id) {
        const BranchPlan& plan = structure.branches[id];
        Branch branch;
        branch.name = id == 0 ? "trunk" : "branch_" + std::to_string(id);
        branch.parent = plan.parent;
        branch.order = plan.order;
        if (plan.parent >= 0) {
            const BranchPlan& parent = structure.branches[static_cast<std::size_t>(plan.parent)];
            const double s = parent.nodes[static_cast<std::size_t>(plan.parent_node)].s;
            branch.attach_parameter =
                static_cast<float>(std::clamp(s / parent.samples.back().s, 0.0, 1.0));
        }
        branch.skeleton.reserve(plan.samples.size());
        for (const Sample& sample : plan.samples)
            branch.skeleton.push_back(
                {to_float(sample.position), static_cast<float>(sample.radius)});
        model.branches.push_back(std::move(branch));

        const TubeLayout layout = tube_layout(plan, d);
        write_tube(out, structure, id, layout, ring_table(tables, layout.sides));
        write_leaves(out, plan, id, leaf);
    }
    assert(out.vertices_written() == counts.vertices);
    assert(out.indices_written() == counts.indices);
    return model;
}

}  // namespace treecage::generator_detail
