// validate_cage: what mean value coordinates need from a cage, checked with messages that say
// what is wrong and where.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <string>
#include <unordered_map>
#include <vector>

#include "treecage/deform/mean_value_coordinates.hpp"

namespace treecage {

namespace {

std::string edge_name(std::uint32_t a, std::uint32_t b) {
    return "edge " + std::to_string(a) + "-" + std::to_string(b);
}

std::string number(double value) {
    char text[32];
    std::snprintf(text, sizeof text, "%.6g", value);
    return text;
}

std::uint32_t find_root(std::vector<std::uint32_t>& parent, std::uint32_t i) {
    while (parent[i] != i) {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    return i;
}

template <class Real>
Status validate_cage_impl(std::span<const Real> cage_vertices,
                          std::span<const std::uint32_t> cage_triangles, const std::string& where) {
    auto fail = [&](const std::string& what) { return Status(Error{where + ": " + what}); };
    if (cage_vertices.size() % 3 != 0)
        return fail("cage vertex array has " + std::to_string(cage_vertices.size()) +
                    " values, not a multiple of 3");
    if (cage_triangles.size() % 3 != 0)
        return fail("cage triangle array has " + std::to_string(cage_triangles.size()) +
                    " indices, not a multiple of 3");
    const std::size_t vertex_count = cage_vertices.size() / 3;
    const std::size_t triangle_count = cage_triangles.size() / 3;
    if (vertex_count < 4 || triangle_count < 4)
        return fail("cage has " + std::to_string(vertex_count) + " vertices and " +
                    std::to_string(triangle_count) +
                    " triangles; a closed cage needs at least 4 of each");

    for (std::size_t v = 0; v < vertex_count; ++v)
        for (int c = 0; c < 3; ++c)
            if (!std::isfinite(cage_vertices[3 * v + c]))
                return fail("cage vertex " + std::to_string(v) +
                            " has a NaN or infinite coordinate");
    for (std::size_t t = 0; t < triangle_count; ++t)
        for (int i = 0; i < 3; ++i)
            if (cage_triangles[3 * t + i] >= vertex_count)
                return fail("cage triangle " + std::to_string(t) + " index " +
                            std::to_string(cage_triangles[3 * t + i]) + " out of range (" +
                            std::to_string(vertex_count) + " vertices)");

    // Positions in double relative to the bounding-box centre, and the cage size.
    std::vector<double> p(cage_vertices.begin(), cage_vertices.end());
    double lo[3], hi[3];
    for (int c = 0; c < 3; ++c) {
        lo[c] = hi[c] = p[c];
        for (std::size_t v = 0; v < vertex_count; ++v) {
            lo[c] = std::min(lo[c], p[3 * v + c]);
            hi[c] = std::max(hi[c], p[3 * v + c]);
        }
    }
    double size2 = 0;
    for (int c = 0; c < 3; ++c)
        size2 += (hi[c] - lo[c]) * (hi[c] - lo[c]);
    const double size = std::sqrt(size2);
    if (!(size > 0)) return fail("cage has zero size (all vertices coincide)");
    for (std::size_t v = 0; v < vertex_count; ++v)
        for (int c = 0; c < 3; ++c)
            p[3 * v + c] -= 0.5 * (lo[c] + hi[c]);

    std::vector<double> triangle_volume(triangle_count);
    for (std::size_t t = 0; t < triangle_count; ++t) {
        const std::uint32_t* tv = &cage_triangles[3 * t];
        const std::string name = "cage triangle " + std::to_string(t) + " (" +
                                 std::to_string(tv[0]) + ", " + std::to_string(tv[1]) + ", " +
                                 std::to_string(tv[2]) + ")";
        if (tv[0] == tv[1] || tv[1] == tv[2] || tv[2] == tv[0])
            return fail(name + " is degenerate: it repeats a vertex");
        const double* a = &p[3 * tv[0]];
        const double* b = &p[3 * tv[1]];
        const double* c = &p[3 * tv[2]];
        const double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        const double e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        const double e3[3] = {c[0] - b[0], c[1] - b[1], c[2] - b[2]};
        const double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                             e1[0] * e2[1] - e1[1] * e2[0]};
        const double twice_area = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        double longest2 = 0;
        for (const double* e : {e1, e2, e3})
            longest2 = std::max(longest2, e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        // Zero area, or a sliver whose corners are collinear to within rounding: its plane and
        // normal are undefined.
        if (twice_area <= 1e-6 * longest2 || longest2 <= 1e-12 * size * size)
            return fail(name + " is degenerate: zero area (collinear or coincident corners)");
        triangle_volume[t] =
            (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2]) +
             a[2] * (b[0] * c[1] - b[1] * c[0])) /
            6.0;
    }

    // Closed, 2-manifold, consistently oriented: each directed edge once, its reverse once.
    std::unordered_map<std::uint64_t, std::uint32_t> directed;  // (from, to) -> triangle
    directed.reserve(3 * triangle_count);
    auto key = [](std::uint32_t from, std::uint32_t to) {
        return (static_cast<std::uint64_t>(from) << 32) | to;
    };
    for (std::uint32_t t = 0; t < triangle_count; ++t)
        for (int i = 0; i < 3; ++i) {
            const std::uint32_t from = cage_triangles[3 * t + i];
            const std::uint32_t to = cage_triangles[3 * t + (i + 1) % 3];
            const auto [it, inserted] = directed.try_emplace(key(from, to), t);
            if (!inserted) {
                const bool reverse_too = directed.count(key(to, from)) != 0;
                return fail(edge_name(from, to) + " is walked in the same direction by cage " +
                            "triangles " + std::to_string(it->second) + " and " +
                            std::to_string(t) +
                            (reverse_too ? ": more than two triangles share it (not 2-manifold)"
                                         : ": inconsistent orientation (a flipped triangle)"));
            }
        }
    std::vector<std::uint32_t> component(triangle_count);
    std::iota(component.begin(), component.end(), 0u);
    for (std::uint32_t t = 0; t < triangle_count; ++t)
        for (int i = 0; i < 3; ++i) {
            const std::uint32_t from = cage_triangles[3 * t + i];
            const std::uint32_t to = cage_triangles[3 * t + (i + 1) % 3];
            const auto it = directed.find(key(to, from));
            if (it == directed.end())
                return fail(edge_name(from, to) + " of cage triangle " + std::to_string(t) +
                            " has no neighbouring triangle: the cage is open (has a hole)");
            const std::uint32_t a = find_root(component, t), b = find_root(component, it->second);
            if (a != b) component[std::max(a, b)] = std::min(a, b);
        }

    // Every vertex used, and the triangles around it form a single fan (2-manifold at vertices).
    std::vector<std::uint32_t> fan_size(vertex_count, 0);
    for (std::uint32_t index : cage_triangles)
        ++fan_size[index];
    for (std::size_t v = 0; v < vertex_count; ++v)
        if (fan_size[v] == 0)
            return fail("cage vertex " + std::to_string(v) + " is used by no triangle");
    std::unordered_map<std::uint64_t, std::uint32_t> link;  // (vertex, next) -> next-next
    link.reserve(3 * triangle_count);
    for (std::uint32_t t = 0; t < triangle_count; ++t)
        for (int i = 0; i < 3; ++i)
            link[key(cage_triangles[3 * t + i], cage_triangles[3 * t + (i + 1) % 3])] =
                cage_triangles[3 * t + (i + 2) % 3];
    std::vector<bool> fan_checked(vertex_count, false);
    for (std::uint32_t t = 0; t < triangle_count; ++t)
        for (int i = 0; i < 3; ++i) {
            const std::uint32_t v = cage_triangles[3 * t + i];
            if (fan_checked[v]) continue;
            fan_checked[v] = true;
            const std::uint32_t start = cage_triangles[3 * t + (i + 1) % 3];
            std::uint32_t next = start, steps = 0;
            do {
                next = link.at(key(v, next));
                ++steps;
            } while (next != start && steps <= fan_size[v]);
            if (steps != fan_size[v])
                return fail("cage vertex " + std::to_string(v) +
                            " joins separate surface sheets (not 2-manifold)");
        }

    // Outward orientation: every connected piece encloses a positive volume.
    std::vector<double> volume(triangle_count, 0.0);
    for (std::uint32_t t = 0; t < triangle_count; ++t)
        volume[find_root(component, t)] += triangle_volume[t];
    for (std::uint32_t t = 0; t < triangle_count; ++t) {
        if (find_root(component, t) != t) continue;
        const double relative = volume[t] / (size * size * size);
        if (relative < -1e-9)
            return fail("cage is inside-out: the piece containing triangle " + std::to_string(t) +
                        " encloses a negative volume (" + number(volume[t]) +
                        "); triangles must wind counter-clockwise seen from outside");
        if (relative <= 1e-9)
            return fail("cage piece containing triangle " + std::to_string(t) +
                        " encloses no volume (flat)");
    }
    return ok_status();
}

}  // namespace

Status validate_cage(std::span<const float> cage_vertices,
                     std::span<const std::uint32_t> cage_triangles, const std::string& where) {
    return validate_cage_impl(cage_vertices, cage_triangles, where);
}

Status validate_cage(std::span<const double> cage_vertices,
                     std::span<const std::uint32_t> cage_triangles, const std::string& where) {
    return validate_cage_impl(cage_vertices, cage_triangles, where);
}

}  // namespace treecage
