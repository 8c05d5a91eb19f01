// Entry points: per-cage precomputation, the OpenMP loop over points (float: blocks of W points
// through the vectorised kernel, with the exact double path for the points it hands back).
//
// Thread-count independence: blocks are fixed groups of W consecutive points whatever the
// schedule, every lane's arithmetic depends only on its own point, and the exact path is per
// point; so any number of threads gives the same bits.

#include "treecage/deform/mean_value_coordinates.hpp"

#include <omp.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <new>
#include <vector>

#include "detail/mvc_cage.hpp"
#include "detail/mvc_kernel.hpp"

namespace treecage {

namespace {

int thread_count(int threads) {
    return threads > 0 ? threads : omp_get_max_threads();
}

std::size_t exact_scratch_doubles(const detail::MvcCage& cage) {
    return 3 * cage.vertex_count + 6 * cage.edge_count + cage.triangle_count;
}

template <class Real>
void mean_value_coordinates_exact(std::span<const Real> points, const detail::MvcCage& cage,
                                  std::span<Real> weights, double tolerance, int threads) {
    const std::size_t point_count = points.size() / 3;
    const std::size_t vertex_count = cage.vertex_count;
#pragma omp parallel num_threads(thread_count(threads))
    {
        std::vector<double> scratch(exact_scratch_doubles(cage));
        std::vector<double> row(vertex_count);
#pragma omp for schedule(static)
        for (std::size_t p = 0; p < point_count; ++p) {
            const double x[3] = {static_cast<double>(points[3 * p]) - cage.centre[0],
                                 static_cast<double>(points[3 * p + 1]) - cage.centre[1],
                                 static_cast<double>(points[3 * p + 2]) - cage.centre[2]};
            detail::mvc_point_exact(cage, x, tolerance, row.data(), scratch.data());
            for (std::size_t v = 0; v < vertex_count; ++v)
                weights[p * vertex_count + v] = static_cast<Real>(row[v]);
        }
    }
}

/// Estimated rounding error, relative to a point's total weight (i.e. in normalised weights),
/// above which one triangle's float contribution is computed in double, and above which the
/// sum of the remaining float contributions sends the point to the exact double path. The
/// estimate is an upper bound, typically 10-30 times the actual error (measured).
constexpr float triangle_accuracy_target = 2e-5f;
constexpr float point_accuracy_target = 2e-3f;

/// Zero-filled, 64-byte aligned floats (the kernel's scratch must start zeroed).
struct AlignedFloats {
    explicit AlignedFloats(std::size_t count)
        : data(static_cast<float*>(
              ::operator new[](count * sizeof(float) + 64, std::align_val_t(64)))) {
        std::memset(data, 0, count * sizeof(float));
    }
    ~AlignedFloats() { ::operator delete[](data, std::align_val_t(64)); }
    AlignedFloats(const AlignedFloats&) = delete;
    AlignedFloats& operator=(const AlignedFloats&) = delete;
    float* data;
};

}  // namespace

void mean_value_coordinates(std::span<const float> points, std::span<const float> cage_vertices,
                            std::span<const std::uint32_t> cage_triangles, std::span<float> weights,
                            int threads) {
    (void)mean_value_coordinates_with_stats(points, cage_vertices, cage_triangles, weights,
                                            threads);
}

MvcStats mean_value_coordinates_with_stats(std::span<const float> points,
                                           std::span<const float> cage_vertices,
                                           std::span<const std::uint32_t> cage_triangles,
                                           std::span<float> weights, int threads,
                                           MvcInstructionSet instruction_set) {
    assert(points.size() % 3 == 0 && cage_vertices.size() % 3 == 0);
    assert(cage_triangles.size() % 3 == 0 && cage_triangles.size() >= 12);
    assert(weights.size() == points.size() / 3 * (cage_vertices.size() / 3));
    const std::vector<double> cage_double(cage_vertices.begin(), cage_vertices.end());
    const detail::MvcCage cage = detail::build_mvc_cage(cage_double, cage_triangles);
    detail::MvcKernelTables tables;
    detail::build_mvc_kernel_tables(cage, triangle_accuracy_target, point_accuracy_target, tables);
    const detail::MvcKernelChoice kernel = instruction_set == MvcInstructionSet::portable
                                               ? detail::mvc_kernel_portable()
                                               : detail::mvc_kernel_best();
    std::size_t recomputed = 0;
    std::uint64_t triangles_in_double = 0;
    const auto width = static_cast<std::size_t>(kernel.width);
    const std::size_t point_count = points.size() / 3;
    const std::size_t vertex_count = cage.vertex_count;
    const std::size_t block_count = (point_count + width - 1) / width;
    const double tolerance = detail::boundary_tolerance_float * cage.size;
    const double scale = 1.0 / cage.size;

#pragma omp parallel num_threads(thread_count(threads))
    {
        AlignedFloats scratch(detail::mvc_kernel_scratch_floats(tables.cage, kernel.width));
        std::vector<double> exact_scratch(exact_scratch_doubles(cage));
        std::vector<double> exact_row(vertex_count);
        float lanes[3 * 16];
#pragma omp for schedule(static) reduction(+ : recomputed, triangles_in_double)
        for (std::size_t b = 0; b < block_count; ++b) {
            const std::size_t first = b * width;
            const std::size_t valid = std::min(width, point_count - first);
            for (std::size_t l = 0; l < width; ++l) {
                const std::size_t p = first + std::min(l, valid - 1);  // pad with the last point
                for (int c = 0; c < 3; ++c)
                    lanes[c * width + l] = static_cast<float>(
                        (static_cast<double>(points[3 * p + c]) - cage.centre[c]) * scale);
            }
            float* rows = &weights[first * vertex_count];
            std::uint32_t redo =
                kernel.kernel(tables.cage, lanes, rows, static_cast<std::uint32_t>(valid),
                              scratch.data, triangles_in_double);
            while (redo != 0) {
                const int l = __builtin_ctz(redo);
                redo &= redo - 1;
                ++recomputed;
                const std::size_t p = first + static_cast<std::size_t>(l);
                const double x[3] = {static_cast<double>(points[3 * p]) - cage.centre[0],
                                     static_cast<double>(points[3 * p + 1]) - cage.centre[1],
                                     static_cast<double>(points[3 * p + 2]) - cage.centre[2]};
                detail::mvc_point_exact(cage, x, tolerance, exact_row.data(), exact_scratch.data());
                for (std::size_t v = 0; v < vertex_count; ++v)
                    rows[l * vertex_count + v] = static_cast<float>(exact_row[v]);
            }
        }
    }
    return {kernel.name, kernel.width, recomputed, triangles_in_double};
}

void mean_value_coordinates(std::span<const double> points, std::span<const double> cage_vertices,
                            std::span<const std::uint32_t> cage_triangles,
                            std::span<double> weights, int threads) {
    assert(points.size() % 3 == 0 && cage_vertices.size() % 3 == 0);
    assert(cage_triangles.size() % 3 == 0 && cage_triangles.size() >= 12);
    assert(weights.size() == points.size() / 3 * (cage_vertices.size() / 3));
    const detail::MvcCage cage = detail::build_mvc_cage(cage_vertices, cage_triangles);
    mean_value_coordinates_exact(points, cage, weights,
                                 detail::boundary_tolerance_double * cage.size, threads);
}

}  // namespace treecage
