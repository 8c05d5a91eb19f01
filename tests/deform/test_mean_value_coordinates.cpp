// Mean value coordinates: the properties every MVC must have (partition of unity, linear
// precision inside and outside, interpolation at the cage vertices, similarity invariance,
// affine reproduction), the exact boundary cases against their analytic weights, thread-count
// independence, and validate_cage's messages.

#include "treecage/deform/mean_value_coordinates.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace treecage {
namespace {

struct Cage {
    std::vector<double> vertices;  // #C×3
    std::vector<std::uint32_t> triangles;
    std::size_t vertex_count() const { return vertices.size() / 3; }
    double diagonal() const {
        double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
        for (std::size_t v = 0; v < vertex_count(); ++v)
            for (int c = 0; c < 3; ++c) {
                lo[c] = std::min(lo[c], vertices[3 * v + c]);
                hi[c] = std::max(hi[c], vertices[3 * v + c]);
            }
        return std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                         (hi[2] - lo[2]) * (hi[2] - lo[2]));
    }
    std::vector<float> vertices_float() const { return {vertices.begin(), vertices.end()}; }
};

/// Adds the quad a-b-c-d (counter-clockwise seen from outside) as two triangles.
void add_quad(Cage& cage, std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t d) {
    cage.triangles.insert(cage.triangles.end(), {a, b, c, a, c, d});
}

/// The box [lo, hi], 8 vertices (index bit 0 = x, bit 1 = y, bit 2 = z), 12 triangles.
Cage box_cage(double x0 = 0, double y0 = 0, double z0 = 0, double x1 = 1, double y1 = 1,
              double z1 = 1) {
    Cage cage;
    for (int v = 0; v < 8; ++v)
        cage.vertices.insert(cage.vertices.end(),
                             {v & 1 ? x1 : x0, v & 2 ? y1 : y0, v & 4 ? z1 : z0});
    add_quad(cage, 0, 2, 3, 1);  // z = z0, normal −z
    add_quad(cage, 4, 5, 7, 6);  // z = z1
    add_quad(cage, 0, 1, 5, 4);  // y = y0
    add_quad(cage, 2, 6, 7, 3);  // y = y1
    add_quad(cage, 0, 4, 6, 2);  // x = x0
    add_quad(cage, 1, 3, 7, 5);  // x = x1
    return cage;
}

/// A prism over a counter-clockwise polygon (in x-y), from z = 0 to z = height; each cap is a fan
/// from an added vertex at (cx, cy), about which the polygon must be star-shaped.
Cage prism_cage(const std::vector<double>& polygon_xy, double height, double cx, double cy) {
    Cage cage;
    const auto n = static_cast<std::uint32_t>(polygon_xy.size() / 2);
    for (double z : {0.0, height})
        for (std::uint32_t i = 0; i < n; ++i)
            cage.vertices.insert(cage.vertices.end(),
                                 {polygon_xy[2 * i], polygon_xy[2 * i + 1], z});
    const std::uint32_t bottom = 2 * n, top = 2 * n + 1;
    cage.vertices.insert(cage.vertices.end(), {cx, cy, 0.0, cx, cy, height});
    for (std::uint32_t i = 0; i < n; ++i) {
        const std::uint32_t j = (i + 1) % n;
        add_quad(cage, i, j, n + j, n + i);
        cage.triangles.insert(cage.triangles.end(), {bottom, j, i, top, n + i, n + j});
    }
    return cage;
}

/// Star-shaped (about its centre) non-convex prism: 5 spikes.
Cage star_cage() {
    std::vector<double> polygon;
    for (int i = 0; i < 10; ++i) {
        const double angle = std::numbers::pi * i / 5.0;
        const double radius = i % 2 ? 0.4 : 1.0;
        polygon.push_back(radius * std::cos(angle));
        polygon.push_back(radius * std::sin(angle));
    }
    return prism_cage(polygon, 0.8, 0.0, 0.0);
}

/// L-shaped prism, non-convex (star-shaped about (0.5, 0.5), where its caps are fanned from).
Cage l_cage() {
    return prism_cage({0, 0, 2, 0, 2, 1, 1, 1, 1, 2, 0, 2}, 1.0, 0.5, 0.5);
}

/// A UV sphere of radius 1: `slices` around, `stacks` bands, 2·slices·(stacks−1) triangles.
Cage sphere_cage(int slices = 12, int stacks = 9) {
    Cage cage;
    cage.vertices.insert(cage.vertices.end(), {0, -1, 0});
    for (int s = 1; s < stacks; ++s) {
        const double phi = std::numbers::pi * s / stacks - std::numbers::pi / 2;
        for (int i = 0; i < slices; ++i) {
            const double angle = 2 * std::numbers::pi * i / slices;
            cage.vertices.insert(
                cage.vertices.end(),
                {std::cos(phi) * std::cos(angle), std::sin(phi), -std::cos(phi) * std::sin(angle)});
        }
    }
    cage.vertices.insert(cage.vertices.end(), {0, 1, 0});
    auto ring = [&](int s, int i) {
        return static_cast<std::uint32_t>(1 + (s - 1) * slices + (i % slices));
    };
    const auto top = static_cast<std::uint32_t>(cage.vertex_count() - 1);
    for (int i = 0; i < slices; ++i) {
        cage.triangles.insert(cage.triangles.end(), {0, ring(1, i + 1), ring(1, i)});
        for (int s = 1; s + 1 < stacks; ++s)
            add_quad(cage, ring(s, i), ring(s, i + 1), ring(s + 1, i + 1), ring(s + 1, i));
        cage.triangles.insert(cage.triangles.end(),
                              {top, ring(stacks - 1, i), ring(stacks - 1, i + 1)});
    }
    return cage;
}

/// A box [0,1]×[0,2]×[0,1] cut into `segments` along y: 4(S+1) vertices, 8S+4 triangles.
Cage subdivided_box_cage(int segments) {
    Cage cage;
    for (int s = 0; s <= segments; ++s) {
        const double y = 2.0 * s / segments;
        cage.vertices.insert(cage.vertices.end(), {0, y, 0, 1, y, 0, 1, y, 1, 0, y, 1});
    }
    auto v = [](int s, int corner) { return static_cast<std::uint32_t>(4 * s + corner % 4); };
    for (int s = 0; s < segments; ++s)
        for (int c = 0; c < 4; ++c)
            add_quad(cage, v(s, c), v(s + 1, c), v(s + 1, c + 1), v(s, c + 1));
    add_quad(cage, v(0, 0), v(0, 1), v(0, 2), v(0, 3));
    add_quad(cage, v(segments, 0), v(segments, 3), v(segments, 2), v(segments, 1));
    return cage;
}

/// An independent textbook implementation (Ju, Schaefer & Warren 2005, their pseudo-code, in
/// long double, angles by atan2), to check the library against: skips triangles whose plane
/// contains x and returns barycentric weights on a triangle.
std::vector<double> reference_weights(const Cage& cage, const double* x) {
    using R = long double;
    const std::size_t n = cage.vertex_count();
    std::vector<R> d(n), u(3 * n), w(n, 0);
    const R eps = 1e-14L * static_cast<R>(cage.diagonal());
    for (std::size_t v = 0; v < n; ++v) {
        R length2 = 0;
        for (int c = 0; c < 3; ++c) {
            u[3 * v + c] = static_cast<R>(cage.vertices[3 * v + c]) - static_cast<R>(x[c]);
            length2 += u[3 * v + c] * u[3 * v + c];
        }
        d[v] = std::sqrt(length2);
        if (d[v] < eps) {
            std::vector<double> delta(n, 0.0);
            delta[v] = 1.0;
            return delta;
        }
        for (int c = 0; c < 3; ++c)
            u[3 * v + c] /= d[v];
    }
    auto cross_length_dot = [&](std::uint32_t a, std::uint32_t b, R& sine, R& cosine) {
        const R* p = &u[3 * a];
        const R* q = &u[3 * b];
        const R c[3] = {p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2],
                        p[0] * q[1] - p[1] * q[0]};
        sine = std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        cosine = p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
    };
    for (std::size_t t = 0; t < cage.triangles.size() / 3; ++t) {
        const std::uint32_t* tv = &cage.triangles[3 * t];
        R theta[3], sine[3];
        for (int i = 0; i < 3; ++i) {
            R s, c;
            cross_length_dot(tv[(i + 1) % 3], tv[(i + 2) % 3], s, c);
            theta[i] = std::atan2(s, c);
            sine[i] = std::sin(theta[i]);
        }
        const R h = (theta[0] + theta[1] + theta[2]) / 2;
        if (std::numbers::pi_v<R> - h < 1e-12L) {
            std::vector<double> bary(n, 0.0);
            R sum = 0;
            R b[3];
            for (int i = 0; i < 3; ++i) {
                b[i] = sine[i] * d[tv[(i + 2) % 3]] * d[tv[(i + 1) % 3]];
                sum += b[i];
            }
            for (int i = 0; i < 3; ++i)
                bary[tv[i]] = static_cast<double>(b[i] / sum);
            return bary;
        }
        const R* u0 = &u[3 * tv[0]];
        const R* u1 = &u[3 * tv[1]];
        const R* u2 = &u[3 * tv[2]];
        const R det = u0[0] * (u1[1] * u2[2] - u1[2] * u2[1]) +
                      u0[1] * (u1[2] * u2[0] - u1[0] * u2[2]) +
                      u0[2] * (u1[0] * u2[1] - u1[1] * u2[0]);
        R c[3], s[3];
        bool coplanar = false;
        for (int i = 0; i < 3; ++i) {
            c[i] =
                2 * std::sin(h) * std::sin(h - theta[i]) / (sine[(i + 1) % 3] * sine[(i + 2) % 3]) -
                1;
            s[i] = (det < 0 ? -1 : 1) * std::sqrt(std::max<R>(0, 1 - c[i] * c[i]));
            if (std::abs(s[i]) <= 1e-12L) coplanar = true;
        }
        if (coplanar) continue;
        for (int i = 0; i < 3; ++i) {
            const int next = (i + 1) % 3, previous = (i + 2) % 3;
            w[tv[i]] += (theta[i] - c[next] * theta[previous] - c[previous] * theta[next]) /
                        (d[tv[i]] * sine[next] * s[previous]);
        }
    }
    R sum = 0;
    for (R value : w)
        sum += value;
    std::vector<double> result(n);
    for (std::size_t v = 0; v < n; ++v)
        result[v] = static_cast<double>(w[v] / sum);
    return result;
}

std::vector<double> weights_double(const Cage& cage, const std::vector<double>& points,
                                   int threads = 0) {
    std::vector<double> w(points.size() / 3 * cage.vertex_count());
    mean_value_coordinates(points, cage.vertices, cage.triangles, w, threads);
    return w;
}

std::vector<float> weights_float(const Cage& cage, const std::vector<float>& points,
                                 int threads = 0) {
    std::vector<float> w(points.size() / 3 * cage.vertex_count());
    const std::vector<float> vertices = cage.vertices_float();
    mean_value_coordinates(points, vertices, cage.triangles, w, threads);
    return w;
}

/// Random points in the cage's bounding box grown by `margin` × its size on each side.
std::vector<double> random_points(const Cage& cage, std::size_t count, double margin,
                                  std::uint32_t seed) {
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (std::size_t v = 0; v < cage.vertex_count(); ++v)
        for (int c = 0; c < 3; ++c) {
            lo[c] = std::min(lo[c], cage.vertices[3 * v + c]);
            hi[c] = std::max(hi[c], cage.vertices[3 * v + c]);
        }
    std::mt19937 rng(seed);
    std::vector<double> points(3 * count);
    for (std::size_t p = 0; p < count; ++p)
        for (int c = 0; c < 3; ++c) {
            const double extent = hi[c] - lo[c];
            std::uniform_real_distribution<double> u(lo[c] - margin * extent,
                                                     hi[c] + margin * extent);
            points[3 * p + c] = u(rng);
        }
    return points;
}

template <class Real>
double max_row_sum_error(const std::vector<Real>& w, std::size_t vertex_count) {
    double worst = 0;
    for (std::size_t p = 0; p < w.size() / vertex_count; ++p) {
        double sum = 0;
        for (std::size_t v = 0; v < vertex_count; ++v)
            sum += static_cast<double>(w[p * vertex_count + v]);
        worst = std::max(worst, std::abs(sum - 1.0));
    }
    return worst;
}

/// max over points of |Σ wᵢ cᵢ − x|.
template <class Real, class PointReal>
double max_reproduction_error(const Cage& cage, const std::vector<Real>& w,
                              const std::vector<PointReal>& points) {
    const std::size_t n = cage.vertex_count();
    double worst = 0;
    for (std::size_t p = 0; p < points.size() / 3; ++p) {
        double error2 = 0;
        for (int c = 0; c < 3; ++c) {
            double sum = 0;
            for (std::size_t v = 0; v < n; ++v)
                sum += static_cast<double>(w[p * n + v]) * cage.vertices[3 * v + c];
            const double d = sum - static_cast<double>(points[3 * p + c]);
            error2 += d * d;
        }
        worst = std::max(worst, std::sqrt(error2));
    }
    return worst;
}

template <class Real>
bool all_finite(const std::vector<Real>& values) {
    return std::all_of(values.begin(), values.end(), [](Real v) { return std::isfinite(v); });
}

struct NamedCage {
    const char* name;
    Cage cage;
};

std::vector<NamedCage> test_cages() {
    return {{"box", box_cage()},       {"flat box", box_cage(-1, 2, 0.5, 3, 2.5, 1.0)},
            {"sphere", sphere_cage()}, {"subdivided box", subdivided_box_cage(4)},
            {"L", l_cage()},           {"star", star_cage()}};
}

TEST(MeanValueCoordinates, PartitionOfUnityAndLinearPrecisionDouble) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::vector<double> points = random_points(c.cage, 2000, 0.5, 1);
        const std::vector<double> w = weights_double(c.cage, points);
        ASSERT_TRUE(all_finite(w));
        EXPECT_LT(max_row_sum_error(w, c.cage.vertex_count()), 1e-12);
        EXPECT_LT(max_reproduction_error(c.cage, w, points), 1e-11 * c.cage.diagonal());
    }
}

TEST(MeanValueCoordinates, PartitionOfUnityAndLinearPrecisionFloat) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::vector<double> points_double = random_points(c.cage, 4000, 0.5, 2);
        const std::vector<float> points(points_double.begin(), points_double.end());
        const std::vector<float> w = weights_float(c.cage, points);
        ASSERT_TRUE(all_finite(w));
        EXPECT_LT(max_row_sum_error(w, c.cage.vertex_count()), 1e-5);
        EXPECT_LE(max_reproduction_error(c.cage, w, points), 1e-5 * c.cage.diagonal());
    }
}

TEST(MeanValueCoordinates, FloatAgreesWithDouble) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::vector<double> points_double = random_points(c.cage, 4000, 0.5, 3);
        const std::vector<float> points(points_double.begin(), points_double.end());
        const std::vector<double> reference =
            weights_double(c.cage, std::vector<double>(points.begin(), points.end()));
        const std::vector<float> w = weights_float(c.cage, points);
        const std::size_t n = c.cage.vertex_count();
        double worst = 0;
        std::vector<double> errors;
        for (std::size_t p = 0; p < points.size() / 3; ++p) {
            double largest = 0, error = 0;
            for (std::size_t v = 0; v < n; ++v) {
                largest = std::max(largest, std::abs(reference[p * n + v]));
                error = std::max(error, std::abs(w[p * n + v] - reference[p * n + v]));
            }
            worst = std::max(worst, error / largest);
            errors.push_back(error / largest);
        }
        std::sort(errors.begin(), errors.end());
        std::printf("%s: median %.3g  99%% %.3g  max %.3g\n", c.name, errors[errors.size() / 2],
                    errors[errors.size() * 99 / 100], errors.back());
        // Measured: inside and just around box-like cages ≤ 1e-5, around a 192-triangle
        // sphere ≤ 3e-5 (see docs/mean-value-coordinates.md).
        EXPECT_LT(worst, 4e-5);
    }
}

TEST(MeanValueCoordinates, DoubleMatchesTextbookReference) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::vector<double> points = random_points(c.cage, 300, 0.5, 4);
        const std::vector<double> w = weights_double(c.cage, points);
        const std::size_t n = c.cage.vertex_count();
        for (std::size_t p = 0; p < points.size() / 3; ++p) {
            const std::vector<double> reference = reference_weights(c.cage, &points[3 * p]);
            double largest = 0;
            for (double r : reference)
                largest = std::max(largest, std::abs(r));
            for (std::size_t v = 0; v < n; ++v)
                ASSERT_NEAR(w[p * n + v], reference[v], 1e-8 * largest)
                    << "point " << p << " (" << points[3 * p] << ", " << points[3 * p + 1] << ", "
                    << points[3 * p + 2] << ") vertex " << v;
        }
    }
}

TEST(MeanValueCoordinates, PositiveInsideConvexCages) {
    for (const Cage& cage : {box_cage(), sphere_cage(), subdivided_box_cage(3)}) {
        std::vector<double> points = random_points(cage, 2000, -0.2, 5);  // shrunken box
        const std::vector<double> w = weights_double(cage, points);
        for (double value : w)
            ASSERT_GT(value, 0.0);
    }
}

/// The boundary cases with their analytic weights, for one cage, in float and double.
template <class Real>
void check_boundary_cases() {
    const Cage cage = box_cage();
    const std::size_t n = 8;
    auto run = [&](const std::vector<double>& x) {
        std::vector<Real> points(x.begin(), x.end());
        std::vector<Real> vertices(cage.vertices.begin(), cage.vertices.end());
        std::vector<Real> w(points.size() / 3 * n);
        mean_value_coordinates(std::span<const Real>(points), std::span<const Real>(vertices),
                               cage.triangles, std::span<Real>(w), 1);
        return w;
    };
    const double tolerance = sizeof(Real) == 4 ? 2e-6 : 1e-12;
    auto expect_weights = [&](const std::vector<double>& x, const std::vector<double>& expected,
                              const char* what) {
        const std::vector<Real> w = run(x);
        for (std::size_t v = 0; v < n; ++v) {
            ASSERT_TRUE(std::isfinite(w[v])) << what;
            EXPECT_NEAR(w[v], expected[v], tolerance) << what << ", vertex " << v;
        }
    };
    // At each vertex: that vertex alone (exactly).
    for (std::size_t v = 0; v < n; ++v) {
        std::vector<double> delta(n, 0.0);
        delta[v] = 1.0;
        const std::vector<Real> w =
            run({cage.vertices[3 * v], cage.vertices[3 * v + 1], cage.vertices[3 * v + 2]});
        for (std::size_t k = 0; k < n; ++k)
            EXPECT_EQ(w[k], static_cast<Real>(delta[k])) << "at vertex " << v;
    }
    // On every edge (box edges and the faces' diagonals), at several parameters: linear
    // interpolation of its two ends.
    for (std::size_t t = 0; t < cage.triangles.size() / 3; ++t)
        for (int i = 0; i < 3; ++i) {
            const std::uint32_t a = cage.triangles[3 * t + i];
            const std::uint32_t b = cage.triangles[3 * t + (i + 1) % 3];
            for (double s : {0.5, 0.25, 0.7, 0.01}) {
                std::vector<double> x(3), expected(n, 0.0);
                for (int c = 0; c < 3; ++c)
                    x[c] = (1 - s) * cage.vertices[3 * a + c] + s * cage.vertices[3 * b + c];
                expected[a] = 1 - s;
                expected[b] = s;
                expect_weights(x, expected, "on an edge");
            }
        }
    // Inside each triangle: its barycentric coordinates.
    for (std::size_t t = 0; t < cage.triangles.size() / 3; ++t) {
        const std::uint32_t* tv = &cage.triangles[3 * t];
        for (const auto& b :
             {std::array<double, 3>{1 / 3.0, 1 / 3.0, 1 / 3.0},
              std::array<double, 3>{0.2, 0.7, 0.1}, std::array<double, 3>{0.05, 0.05, 0.9}}) {
            std::vector<double> x(3, 0.0), expected(n, 0.0);
            for (int i = 0; i < 3; ++i) {
                for (int c = 0; c < 3; ++c)
                    x[c] += b[i] * cage.vertices[3 * tv[i] + c];
                expected[tv[i]] = b[i];
            }
            expect_weights(x, expected, "on a face");
        }
    }
}

TEST(MeanValueCoordinates, BoundaryCasesFloat) {
    check_boundary_cases<float>();
}

TEST(MeanValueCoordinates, BoundaryCasesDouble) {
    check_boundary_cases<double>();
}

/// Points on a face's plane outside the face and on an edge's extended line: the coplanar
/// faces contribute nothing; the weights are those of the other faces (the textbook reference
/// skips the same faces), continuous with points just off the plane, never NaN.
TEST(MeanValueCoordinates, FacePlaneAndExtendedEdgeLine) {
    const Cage cage = box_cage();
    const std::vector<std::vector<double>> cases = {
        {1.5, 0.5, 1.0},   // plane z = 1, outside the top face
        {0.3, -0.7, 0.0},  // plane z = 0, outside
        {1.5, 0.0, 0.0},   // extended line of the edge (0,0,0)-(1,0,0)
        {-0.5, 1.0, 1.0},  // extended line of the edge (0,1,1)-(1,1,1)
        {0.0, 0.0, 3.0},   // extended line of a vertical edge
        {2.0, 2.0, 0.0},   // extended line of the bottom face's diagonal (0,0,0)-(1,1,0)
    };
    for (const std::vector<double>& x : cases) {
        SCOPED_TRACE(::testing::Message() << x[0] << " " << x[1] << " " << x[2]);
        const std::vector<double> reference = reference_weights(cage, x.data());
        const std::vector<double> w = weights_double(cage, x);
        const std::vector<float> wf = weights_float(cage, std::vector<float>(x.begin(), x.end()));
        // Just off the plane or line, in a few directions: the limit agrees.
        std::vector<double> nearby;
        for (const auto& offset : {std::array<double, 3>{1e-7, 0, 0},
                                   {0, -1e-7, 0},
                                   {0, 0, 1e-7},
                                   {-0.6e-7, 0.6e-7, -0.6e-7}})
            for (int c = 0; c < 3; ++c)
                nearby.push_back(x[c] + offset[c]);
        const std::vector<double> wn = weights_double(cage, nearby);
        double sum = 0;
        for (std::size_t v = 0; v < 8; ++v) {
            ASSERT_TRUE(std::isfinite(w[v]) && std::isfinite(wf[v]));
            EXPECT_NEAR(w[v], reference[v], 1e-12);
            EXPECT_NEAR(wf[v], reference[v], 2e-6);
            for (std::size_t k = 0; k < 4; ++k)
                EXPECT_NEAR(wn[8 * k + v], w[v], 1e-5) << "continuity";
            sum += w[v];
        }
        EXPECT_NEAR(sum, 1.0, 1e-12);
        EXPECT_LT(max_reproduction_error(cage, w, x), 1e-12);
        EXPECT_LT(max_reproduction_error(cage, wf, x), 1e-5 * cage.diagonal());
    }
}

/// A rigid motion with uniform scale leaves mean value coordinates unchanged.
TEST(MeanValueCoordinates, SimilarityInvariance) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        std::mt19937 rng(6);
        std::normal_distribution<double> normal;
        // Random rotation from a normalised quaternion, scale 0.37, random translation.
        double q[4] = {normal(rng), normal(rng), normal(rng), normal(rng)};
        const double ql = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (double& value : q)
            value /= ql;
        const double r[9] = {1 - 2 * (q[2] * q[2] + q[3] * q[3]), 2 * (q[1] * q[2] - q[0] * q[3]),
                             2 * (q[1] * q[3] + q[0] * q[2]),     2 * (q[1] * q[2] + q[0] * q[3]),
                             1 - 2 * (q[1] * q[1] + q[3] * q[3]), 2 * (q[2] * q[3] - q[0] * q[1]),
                             2 * (q[1] * q[3] - q[0] * q[2]),     2 * (q[2] * q[3] + q[0] * q[1]),
                             1 - 2 * (q[1] * q[1] + q[2] * q[2])};
        const double scale = 0.37, shift[3] = {3.0, -1.0, 2.5};
        auto transform = [&](const std::vector<double>& in) {
            std::vector<double> out(in.size());
            for (std::size_t i = 0; i < in.size() / 3; ++i)
                for (int row = 0; row < 3; ++row)
                    out[3 * i + row] =
                        scale * (r[3 * row] * in[3 * i] + r[3 * row + 1] * in[3 * i + 1] +
                                 r[3 * row + 2] * in[3 * i + 2]) +
                        shift[row];
            return out;
        };
        const std::vector<double> points = random_points(c.cage, 500, 0.5, 7);
        Cage moved = c.cage;
        moved.vertices = transform(c.cage.vertices);
        const std::vector<double> w = weights_double(c.cage, points);
        const std::vector<double> wm = weights_double(moved, transform(points));
        for (std::size_t i = 0; i < w.size(); ++i)
            ASSERT_NEAR(w[i], wm[i], 1e-9);
        const std::vector<float> points_float(points.begin(), points.end());
        const std::vector<double> moved_points = transform(points);
        const std::vector<float> wf = weights_float(c.cage, points_float);
        const std::vector<float> wfm =
            weights_float(moved, std::vector<float>(moved_points.begin(), moved_points.end()));
        for (std::size_t i = 0; i < wf.size(); ++i)
            ASSERT_NEAR(wf[i], wfm[i], 1e-4);
    }
}

/// Any affine map of the cage carries each point to the same affine map of the point (linear
/// precision, which is what deformation relies on). Mean value coordinates themselves are not
/// affine invariant (only similarity invariant), so the weights are computed once, at rest.
TEST(MeanValueCoordinates, AffineMapsAreReproduced) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        std::mt19937 rng(8);
        std::uniform_real_distribution<double> u(-1, 1);
        double a[12];
        for (double& value : a)
            value = u(rng);
        for (int i = 0; i < 3; ++i)
            a[4 * i] += 2;  // keep it well conditioned
        auto map = [&](const double* p, double* out) {
            for (int row = 0; row < 3; ++row)
                out[row] = a[4 * row] * p[0] + a[4 * row + 1] * p[1] + a[4 * row + 2] * p[2] +
                           a[4 * row + 3];
        };
        const std::vector<double> points = random_points(c.cage, 1000, 0.5, 9);
        const std::vector<double> w = weights_double(c.cage, points);
        const std::vector<float> wf =
            weights_float(c.cage, std::vector<float>(points.begin(), points.end()));
        const std::size_t n = c.cage.vertex_count();
        std::vector<double> mapped_cage(3 * n);
        for (std::size_t v = 0; v < n; ++v)
            map(&c.cage.vertices[3 * v], &mapped_cage[3 * v]);
        double worst = 0, worst_float = 0;
        for (std::size_t p = 0; p < points.size() / 3; ++p) {
            double expected[3];
            map(&points[3 * p], expected);
            for (int k = 0; k < 3; ++k) {
                double sum = 0, sum_float = 0;
                for (std::size_t v = 0; v < n; ++v) {
                    sum += w[p * n + v] * mapped_cage[3 * v + k];
                    sum_float += wf[p * n + v] * mapped_cage[3 * v + k];
                }
                worst = std::max(worst, std::abs(sum - expected[k]));
                worst_float = std::max(worst_float, std::abs(sum_float - expected[k]));
            }
        }
        EXPECT_LT(worst, 1e-10 * c.cage.diagonal());
        EXPECT_LT(worst_float, 3e-5 * c.cage.diagonal());
    }
}

/// Scaling the scene (cage and points) by 1e-3 or 1e3 gives the same weights, boundary cases
/// included (tolerances are relative to the cage size).
TEST(MeanValueCoordinates, ScaleInvariance) {
    const Cage cage = sphere_cage();
    std::vector<double> points = random_points(cage, 400, 0.5, 10);
    // Boundary points: a vertex, an edge midpoint, a face centre.
    const std::uint32_t* tv = &cage.triangles[30];
    for (int c = 0; c < 3; ++c)
        points.push_back(cage.vertices[3 * tv[0] + c]);
    for (int c = 0; c < 3; ++c)
        points.push_back(0.5 * (cage.vertices[3 * tv[0] + c] + cage.vertices[3 * tv[1] + c]));
    for (int c = 0; c < 3; ++c)
        points.push_back((cage.vertices[3 * tv[0] + c] + cage.vertices[3 * tv[1] + c] +
                          cage.vertices[3 * tv[2] + c]) /
                         3);
    const std::vector<double> w = weights_double(cage, points);
    const std::vector<float> wf =
        weights_float(cage, std::vector<float>(points.begin(), points.end()));
    for (double factor : {1e-3, 1e3}) {
        SCOPED_TRACE(factor);
        Cage scaled = cage;
        for (double& value : scaled.vertices)
            value *= factor;
        std::vector<double> scaled_points = points;
        for (double& value : scaled_points)
            value *= factor;
        const std::vector<double> ws = weights_double(scaled, scaled_points);
        for (std::size_t i = 0; i < w.size(); ++i)
            ASSERT_NEAR(w[i], ws[i], 1e-10);
        const std::vector<float> wfs =
            weights_float(scaled, std::vector<float>(scaled_points.begin(), scaled_points.end()));
        for (std::size_t i = 0; i < wf.size(); ++i)
            ASSERT_NEAR(wf[i], wfs[i], 2e-5);
    }
}

/// |Σ w − 1| relative to Σ |w|: 1e6 cage sizes away the weights must be ~1e6 in size to
/// reproduce the point, so rounding them to float or double leaves that much in the sum.
template <class Real>
double max_relative_row_sum_error(const std::vector<Real>& w, std::size_t vertex_count) {
    double worst = 0;
    for (std::size_t p = 0; p < w.size() / vertex_count; ++p) {
        double sum = 0, magnitude = 0;
        for (std::size_t v = 0; v < vertex_count; ++v) {
            sum += static_cast<double>(w[p * vertex_count + v]);
            magnitude += std::abs(static_cast<double>(w[p * vertex_count + v]));
        }
        worst = std::max(worst, std::abs(sum - 1.0) / magnitude);
    }
    return worst;
}

TEST(MeanValueCoordinates, FarPointsStayFinite) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        std::vector<double> points;
        std::mt19937 rng(11);
        std::normal_distribution<double> normal;
        for (int p = 0; p < 64; ++p) {
            double d[3] = {normal(rng), normal(rng), normal(rng)};
            const double length = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            for (double& value : d)
                points.push_back(value / length * 1e6 * c.cage.diagonal());
        }
        points.insert(points.end(), {1e6 * c.cage.diagonal(), 0, 0});  // axis-aligned too
        const std::vector<double> w = weights_double(c.cage, points);
        const std::vector<float> wf =
            weights_float(c.cage, std::vector<float>(points.begin(), points.end()));
        ASSERT_TRUE(all_finite(w));
        ASSERT_TRUE(all_finite(wf));
        EXPECT_LT(max_relative_row_sum_error(w, c.cage.vertex_count()), 1e-14);
        EXPECT_LT(max_relative_row_sum_error(wf, c.cage.vertex_count()), 1e-6);
        // Moderately far (100 cage sizes): still partition of unity to float rounding.
        std::vector<double> nearer = points;
        for (double& value : nearer)
            value *= 1e-4;
        const std::vector<float> wn =
            weights_float(c.cage, std::vector<float>(nearer.begin(), nearer.end()));
        EXPECT_LT(max_relative_row_sum_error(wn, c.cage.vertex_count()), 1e-6);
    }
}

TEST(MeanValueCoordinates, InterpolatesAtCageVertices) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::size_t n = c.cage.vertex_count();
        const std::vector<double> w = weights_double(c.cage, c.cage.vertices);
        const std::vector<float> wf = weights_float(c.cage, c.cage.vertices_float());
        for (std::size_t p = 0; p < n; ++p)
            for (std::size_t v = 0; v < n; ++v) {
                EXPECT_EQ(w[p * n + v], p == v ? 1.0 : 0.0);
                EXPECT_EQ(wf[p * n + v], p == v ? 1.0f : 0.0f);
            }
    }
}

TEST(MeanValueCoordinates, BitIdenticalForAnyThreadCount) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        // An odd count, so that the last SIMD block is partial, plus boundary points.
        std::vector<double> points = random_points(c.cage, 1001, 0.5, 12);
        points.insert(points.end(), c.cage.vertices.begin(), c.cage.vertices.begin() + 9);
        const std::vector<float> points_float(points.begin(), points.end());
        const std::vector<float> vertices = c.cage.vertices_float();
        for (MvcInstructionSet isa : {MvcInstructionSet::best, MvcInstructionSet::portable}) {
            std::vector<float> one(points.size() / 3 * c.cage.vertex_count());
            std::vector<float> two(one.size()), three(one.size());
            (void)mean_value_coordinates_with_stats(points_float, vertices, c.cage.triangles, one,
                                                    1, isa);
            (void)mean_value_coordinates_with_stats(points_float, vertices, c.cage.triangles, two,
                                                    2, isa);
            (void)mean_value_coordinates_with_stats(points_float, vertices, c.cage.triangles, three,
                                                    3, isa);
            EXPECT_EQ(std::memcmp(one.data(), two.data(), one.size() * sizeof(float)), 0);
            EXPECT_EQ(std::memcmp(one.data(), three.data(), one.size() * sizeof(float)), 0);
        }
        const std::vector<double> one = weights_double(c.cage, points, 1);
        const std::vector<double> two = weights_double(c.cage, points, 2);
        EXPECT_EQ(std::memcmp(one.data(), two.data(), one.size() * sizeof(double)), 0);
    }
}

/// Points that see some cage triangle nearly edge-on: on the extension of a random triangle's
/// plane, 0.3 to 1.5 cage sizes from its centroid, lifted off the plane by 1e-5 to 3e-2 of that
/// distance (either side).
std::vector<double> edge_on_points(const Cage& cage, std::size_t count, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_int_distribution<std::size_t> pick(0, cage.triangles.size() / 3 - 1);
    std::uniform_real_distribution<double> u(-1.5, 1.5), lift(-5, -1.5);
    const double size = cage.diagonal();
    std::vector<double> points;
    while (points.size() < 3 * count) {
        const std::uint32_t* tv = &cage.triangles[3 * pick(rng)];
        const double* p[3] = {&cage.vertices[3 * tv[0]], &cage.vertices[3 * tv[1]],
                              &cage.vertices[3 * tv[2]]};
        double e1[3], e2[3], centroid[3];
        for (int c = 0; c < 3; ++c) {
            e1[c] = p[1][c] - p[0][c];
            e2[c] = p[2][c] - p[0][c];
            centroid[c] = (p[0][c] + p[1][c] + p[2][c]) / 3;
        }
        double normal[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                            e1[0] * e2[1] - e1[1] * e2[0]};
        const double normal_length =
            std::sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2]);
        for (double& value : normal)
            value /= normal_length;
        double r[3] = {u(rng) * size, u(rng) * size, u(rng) * size};
        const double along = r[0] * normal[0] + r[1] * normal[1] + r[2] * normal[2];
        for (int c = 0; c < 3; ++c)
            r[c] -= along * normal[c];
        const double distance = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
        if (distance < 0.3 * size || distance > 1.5 * size) continue;
        const double height = (rng() % 2 ? 1.0 : -1.0) * distance * std::pow(10.0, lift(rng));
        for (int c = 0; c < 3; ++c)
            points.push_back(centroid[c] + r[c] + height * normal[c]);
    }
    return points;
}

/// The (point, triangle) pairs that float cannot resolve are computed in double, a batch of 4
/// (AVX2) or 2 (SSE2) pairs at a time with a vector atan2. On points that see triangles nearly
/// edge-on, where most pairs take that path, the weights agree with the double overload (the
/// scalar exact path, std::atan2) to the float kernel's accuracy, reproduce the point, and do
/// not depend on the thread count.
TEST(MeanValueCoordinates, EdgeOnTrianglesInDouble) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::vector<double> generated = edge_on_points(c.cage, 1003, 14);
        const std::vector<float> points(generated.begin(), generated.end());
        const std::vector<double> reference =
            weights_double(c.cage, std::vector<double>(points.begin(), points.end()));
        const std::vector<float> vertices = c.cage.vertices_float();
        const std::size_t n = c.cage.vertex_count(), count = points.size() / 3;
        for (MvcInstructionSet isa : {MvcInstructionSet::best, MvcInstructionSet::portable}) {
            std::vector<float> one(count * n), two(one.size()), three(one.size());
            const MvcStats stats =
                mean_value_coordinates_with_stats(points, vertices, c.cage.triangles, one, 1, isa);
            SCOPED_TRACE(stats.instruction_set);
            (void)mean_value_coordinates_with_stats(points, vertices, c.cage.triangles, two, 2,
                                                    isa);
            (void)mean_value_coordinates_with_stats(points, vertices, c.cage.triangles, three, 3,
                                                    isa);
            std::printf(
                "%s %s: %.2f triangles in double per point, %.1f%% points recomputed\n", c.name,
                stats.instruction_set,
                static_cast<double>(stats.triangles_in_double) / static_cast<double>(count),
                100.0 * static_cast<double>(stats.points_recomputed) / static_cast<double>(count));
            // The path under test runs: at least one pair per point on average.
            EXPECT_GE(stats.triangles_in_double, count);
            ASSERT_TRUE(all_finite(one));
            double worst = 0;
            for (std::size_t p = 0; p < count; ++p) {
                double largest = 0, error = 0;
                for (std::size_t v = 0; v < n; ++v) {
                    largest = std::max(largest, std::abs(reference[p * n + v]));
                    error = std::max(error, std::abs(one[p * n + v] - reference[p * n + v]));
                }
                worst = std::max(worst, error / largest);
            }
            EXPECT_LT(worst, 4e-5);
            EXPECT_LE(max_reproduction_error(c.cage, one, points), 1e-5 * c.cage.diagonal());
            EXPECT_EQ(std::memcmp(one.data(), two.data(), one.size() * sizeof(float)), 0);
            EXPECT_EQ(std::memcmp(one.data(), three.data(), one.size() * sizeof(float)), 0);
        }
    }
}

/// A point's float weights do not depend on the points it shares a block of SIMD lanes with:
/// the double pass computes each (edge, lane) term once for all the triangles that need it and
/// the triangles of a block several lanes at a time, and none of that may leak between lanes.
/// The same points in reverse and shuffled order, and some alone, give the same bits.
TEST(MeanValueCoordinates, WeightsDoNotDependOnNeighbouringPoints) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        std::vector<double> generated = random_points(c.cage, 600, 0.5, 21);
        const std::vector<double> edge_on = edge_on_points(c.cage, 403, 22);
        generated.insert(generated.end(), edge_on.begin(), edge_on.end());
        const std::vector<float> points(generated.begin(), generated.end());
        const std::size_t n = c.cage.vertex_count(), count = points.size() / 3;
        std::vector<std::size_t> order(count);
        for (std::size_t p = 0; p < count; ++p)
            order[p] = p;
        std::mt19937 rng(23);
        std::shuffle(order.begin(), order.end(), rng);
        std::vector<float> shuffled(points.size());
        for (std::size_t p = 0; p < count; ++p)
            for (int k = 0; k < 3; ++k)
                shuffled[3 * p + k] = points[3 * order[p] + k];
        std::vector<float> reversed(points.size());
        for (std::size_t p = 0; p < count; ++p)
            for (int k = 0; k < 3; ++k)
                reversed[3 * p + k] = points[3 * (count - 1 - p) + k];
        const std::vector<float> vertices = c.cage.vertices_float();
        for (MvcInstructionSet isa : {MvcInstructionSet::best, MvcInstructionSet::portable}) {
            std::vector<float> w(count * n), w_shuffled(w.size()), w_reversed(w.size());
            const MvcStats stats =
                mean_value_coordinates_with_stats(points, vertices, c.cage.triangles, w, 1, isa);
            SCOPED_TRACE(stats.instruction_set);
            // The double pass runs, for several lanes of most blocks.
            EXPECT_GE(stats.triangles_in_double, count);
            (void)mean_value_coordinates_with_stats(shuffled, vertices, c.cage.triangles,
                                                    w_shuffled, 1, isa);
            (void)mean_value_coordinates_with_stats(reversed, vertices, c.cage.triangles,
                                                    w_reversed, 1, isa);
            std::size_t differing = 0;
            for (std::size_t p = 0; p < count; ++p) {
                differing +=
                    std::memcmp(&w[order[p] * n], &w_shuffled[p * n], n * sizeof(float)) != 0;
                differing += std::memcmp(&w[(count - 1 - p) * n], &w_reversed[p * n],
                                         n * sizeof(float)) != 0;
            }
            for (std::size_t p = 0; p < count; p += 10) {
                std::vector<float> alone(n);
                (void)mean_value_coordinates_with_stats(std::span<const float>(&points[3 * p], 3),
                                                        vertices, c.cage.triangles, alone, 1, isa);
                differing += std::memcmp(&w[p * n], alone.data(), n * sizeof(float)) != 0;
            }
            EXPECT_EQ(differing, 0u);
        }
    }
}

/// The portable (SSE2) and the best (AVX2+FMA) float kernels agree to their accuracy.
TEST(MeanValueCoordinates, InstructionSetsAgree) {
    for (const NamedCage& c : test_cages()) {
        SCOPED_TRACE(c.name);
        const std::vector<double> points = random_points(c.cage, 2000, 0.5, 13);
        const std::vector<float> points_float(points.begin(), points.end());
        const std::vector<float> vertices = c.cage.vertices_float();
        std::vector<float> best(points.size() / 3 * c.cage.vertex_count()), portable(best.size());
        const MvcStats best_stats = mean_value_coordinates_with_stats(
            points_float, vertices, c.cage.triangles, best, 0, MvcInstructionSet::best);
        const MvcStats portable_stats = mean_value_coordinates_with_stats(
            points_float, vertices, c.cage.triangles, portable, 0, MvcInstructionSet::portable);
        EXPECT_EQ(portable_stats.lanes, 4);
        EXPECT_GE(best_stats.lanes, 4);
        for (std::size_t i = 0; i < best.size(); ++i)
            ASSERT_NEAR(best[i], portable[i], 2e-5);
    }
}

void expect_cage_error(const std::vector<double>& vertices,
                       const std::vector<std::uint32_t>& triangles, const std::string& fragment) {
    const Status status = validate_cage(std::span<const double>(vertices), triangles, "cage.json");
    ASSERT_FALSE(status.ok()) << "expected an error mentioning '" << fragment << "'";
    EXPECT_EQ(status.error().message.rfind("cage.json: ", 0), 0u) << status.error().message;
    EXPECT_NE(status.error().message.find(fragment), std::string::npos) << status.error().message;
    // The float overload says the same.
    const std::vector<float> vertices_float(vertices.begin(), vertices.end());
    const Status float_status =
        validate_cage(std::span<const float>(vertices_float), triangles, "cage.json");
    ASSERT_FALSE(float_status.ok());
}

TEST(ValidateCage, AcceptsTheTestCages) {
    for (const NamedCage& c : test_cages()) {
        const std::vector<float> vertices = c.cage.vertices_float();
        const Status status =
            validate_cage(std::span<const float>(vertices), c.cage.triangles, c.name);
        EXPECT_TRUE(status.ok()) << (status.ok() ? "" : status.error().message);
    }
}

TEST(ValidateCage, RejectsAnOpenCage) {
    Cage cage = box_cage();
    cage.triangles.resize(cage.triangles.size() - 3);  // drop triangle 11
    expect_cage_error(cage.vertices, cage.triangles, "open");
    expect_cage_error(cage.vertices, cage.triangles, "has no neighbouring triangle");
}

TEST(ValidateCage, RejectsAFlippedTriangle) {
    Cage cage = box_cage();
    std::swap(cage.triangles[3 * 4 + 1], cage.triangles[3 * 4 + 2]);
    expect_cage_error(cage.vertices, cage.triangles, "inconsistent orientation");
    expect_cage_error(cage.vertices, cage.triangles, "triangles ");
}

TEST(ValidateCage, RejectsAnInsideOutCage) {
    Cage cage = box_cage();
    for (std::size_t t = 0; t < cage.triangles.size() / 3; ++t)
        std::swap(cage.triangles[3 * t + 1], cage.triangles[3 * t + 2]);
    expect_cage_error(cage.vertices, cage.triangles, "inside-out");
}

TEST(ValidateCage, RejectsADegenerateTriangle) {
    Cage cage = box_cage();
    cage.triangles[3 * 5 + 2] = cage.triangles[3 * 5];  // repeated index
    expect_cage_error(cage.vertices, cage.triangles, "cage triangle 5");
    expect_cage_error(cage.vertices, cage.triangles, "degenerate");
    // Zero area: vertex 3 moved onto the line through vertices 0 and 2, so that triangle 0,
    // (0, 2, 3), has collinear corners.
    Cage flat = box_cage();
    flat.vertices[3 * 3] = 0.0;
    flat.vertices[3 * 3 + 1] = 0.5;
    expect_cage_error(flat.vertices, flat.triangles, "zero area");
    expect_cage_error(flat.vertices, flat.triangles, "cage triangle 0");
}

TEST(ValidateCage, RejectsNanCoordinates) {
    Cage cage = box_cage();
    cage.vertices[3 * 6 + 1] = std::numeric_limits<double>::quiet_NaN();
    expect_cage_error(cage.vertices, cage.triangles, "cage vertex 6 has a NaN or infinite");
    cage = box_cage();
    cage.vertices[3 * 2] = std::numeric_limits<double>::infinity();
    expect_cage_error(cage.vertices, cage.triangles, "cage vertex 2 has a NaN or infinite");
}

TEST(ValidateCage, RejectsOutOfRangeIndices) {
    Cage cage = box_cage();
    cage.triangles[3 * 7 + 1] = 8;
    expect_cage_error(cage.vertices, cage.triangles, "cage triangle 7 index 8 out of range");
}

TEST(ValidateCage, RejectsNonManifoldAndTooSmallCages) {
    // Two boxes sharing one edge: four triangles on that edge.
    Cage a = box_cage(), b = box_cage(1, 1, 0, 2, 2, 1);
    Cage both = a;
    both.vertices.insert(both.vertices.end(), b.vertices.begin(), b.vertices.end());
    for (std::uint32_t index : b.triangles)
        both.triangles.push_back(index + 8);
    // Weld b's vertex 0 (1,1,0) to a's vertex 3 and b's vertex 4 (1,1,1) to a's vertex 7.
    for (std::uint32_t& index : both.triangles) {
        if (index == 8) index = 3;
        if (index == 12) index = 7;
    }
    expect_cage_error(both.vertices, both.triangles, "not 2-manifold");
    expect_cage_error({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2}, "at least 4");
}

}  // namespace
}  // namespace treecage
