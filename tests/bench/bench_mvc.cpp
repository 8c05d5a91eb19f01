// Mean value coordinate binding throughput, in point·faces per second (points × cage triangles /
// seconds), on the cages trees use: a box (12 triangles), a box subdivided into S = 4 segments
// (36 triangles) and a ~200-triangle sphere-like cage. For each: the float kernel and the double
// path on one thread and on all, and a straightforward scalar double implementation (the
// textbook algorithm, as mainstream libraries write it) timed in the same run; medians of
// several runs. Prints the ratio to the goal of 7.5e7 point·faces/s per core in float (ten times
// a mainstream double implementation measured on this kind of machine) and the speed-up over
// the scalar reference.
//
// Points: uniform in the cage's bounding box ("in box": mostly inside, as a branch's mesh fills
// its cage) and in the box grown by half its size on every side ("around": mostly outside, as
// the crown is for the trunk's cage).
//
// The float kernel's one-thread rate is also given per second of the thread's CPU time, which
// leaves out the time the thread waits for a core on a loaded machine.
//
// Options: --smoke (tiny size, one run), --cage box|box-s4|sphere and --points in|around (only
// that case), --float-only (skip the double path and the scalar reference), --help.

#include <omp.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <functional>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "benchmark_support.hpp"
#include "treecage/deform/mean_value_coordinates.hpp"

namespace {

constexpr double goal_per_core = 7.5e7;

struct Cage {
    std::string name;
    std::vector<double> vertices;
    std::vector<std::uint32_t> triangles;
    std::size_t vertex_count() const { return vertices.size() / 3; }
    std::size_t triangle_count() const { return triangles.size() / 3; }
};

void add_quad(Cage& cage, std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t d) {
    cage.triangles.insert(cage.triangles.end(), {a, b, c, a, c, d});
}

/// A box 0.3 × 2 × 0.4 (a branch's cage) cut into `segments` along y.
Cage subdivided_box(int segments) {
    Cage cage;
    cage.name = segments == 1 ? "box" : "box S=" + std::to_string(segments);
    for (int s = 0; s <= segments; ++s) {
        const double y = 2.0 * s / segments;
        cage.vertices.insert(cage.vertices.end(), {0, y, 0, 0.3, y, 0, 0.3, y, 0.4, 0, y, 0.4});
    }
    auto v = [](int s, int corner) { return static_cast<std::uint32_t>(4 * s + corner % 4); };
    for (int s = 0; s < segments; ++s)
        for (int c = 0; c < 4; ++c)
            add_quad(cage, v(s, c), v(s + 1, c), v(s + 1, c + 1), v(s, c + 1));
    add_quad(cage, v(0, 0), v(0, 1), v(0, 2), v(0, 3));
    add_quad(cage, v(segments, 0), v(segments, 3), v(segments, 2), v(segments, 1));
    return cage;
}

/// A UV sphere, 12 slices × 9 stacks: 98 vertices, 192 triangles.
Cage sphere() {
    const int slices = 12, stacks = 9;
    Cage cage;
    cage.name = "sphere (192 triangles)";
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

std::vector<double> random_points(const Cage& cage, std::size_t count, double margin) {
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (std::size_t v = 0; v < cage.vertex_count(); ++v)
        for (int c = 0; c < 3; ++c) {
            lo[c] = std::min(lo[c], cage.vertices[3 * v + c]);
            hi[c] = std::max(hi[c], cage.vertices[3 * v + c]);
        }
    std::mt19937 rng(42);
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

/// The straightforward scalar double implementation: Ju, Schaefer & Warren's pseudo-code per
/// point (normalised directions, per-triangle trigonometry), with atan2 angles.
void reference_mean_value_coordinates(const std::vector<double>& points, const Cage& cage,
                                      std::vector<double>& weights) {
    const std::size_t n = cage.vertex_count();
    std::vector<double> d(n), u(3 * n);
    for (std::size_t p = 0; p < points.size() / 3; ++p) {
        double* w = &weights[p * n];
        const double* x = &points[3 * p];
        bool done = false;
        for (std::size_t v = 0; v < n && !done; ++v) {
            double length2 = 0;
            for (int c = 0; c < 3; ++c) {
                u[3 * v + c] = cage.vertices[3 * v + c] - x[c];
                length2 += u[3 * v + c] * u[3 * v + c];
            }
            d[v] = std::sqrt(length2);
            if (d[v] < 1e-12) {
                std::fill(w, w + n, 0.0);
                w[v] = 1;
                done = true;
            }
            for (int c = 0; c < 3; ++c)
                u[3 * v + c] /= d[v];
        }
        if (done) continue;
        std::fill(w, w + n, 0.0);
        for (std::size_t t = 0; t < cage.triangle_count() && !done; ++t) {
            const std::uint32_t* tv = &cage.triangles[3 * t];
            double theta[3], sine[3];
            for (int i = 0; i < 3; ++i) {
                const double* a = &u[3 * tv[(i + 1) % 3]];
                const double* b = &u[3 * tv[(i + 2) % 3]];
                const double cx = a[1] * b[2] - a[2] * b[1], cy = a[2] * b[0] - a[0] * b[2],
                             cz = a[0] * b[1] - a[1] * b[0];
                theta[i] = std::atan2(std::sqrt(cx * cx + cy * cy + cz * cz),
                                      a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
                sine[i] = std::sin(theta[i]);
            }
            const double h = (theta[0] + theta[1] + theta[2]) / 2;
            if (std::numbers::pi - h < 1e-12) {
                std::fill(w, w + n, 0.0);
                for (int i = 0; i < 3; ++i)
                    w[tv[i]] = sine[i] * d[tv[(i + 1) % 3]] * d[tv[(i + 2) % 3]];
                done = true;
                break;
            }
            const double* u0 = &u[3 * tv[0]];
            const double* u1 = &u[3 * tv[1]];
            const double* u2 = &u[3 * tv[2]];
            const double det = u0[0] * (u1[1] * u2[2] - u1[2] * u2[1]) +
                               u0[1] * (u1[2] * u2[0] - u1[0] * u2[2]) +
                               u0[2] * (u1[0] * u2[1] - u1[1] * u2[0]);
            double c[3], s[3];
            bool coplanar = false;
            for (int i = 0; i < 3; ++i) {
                c[i] = 2 * std::sin(h) * std::sin(h - theta[i]) /
                           (sine[(i + 1) % 3] * sine[(i + 2) % 3]) -
                       1;
                s[i] = std::copysign(std::sqrt(std::max(0.0, 1 - c[i] * c[i])), det);
                if (std::abs(s[i]) <= 1e-10) coplanar = true;
            }
            if (coplanar) continue;
            for (int i = 0; i < 3; ++i) {
                const int next = (i + 1) % 3, previous = (i + 2) % 3;
                w[tv[i]] += (theta[i] - c[next] * theta[previous] - c[previous] * theta[next]) /
                            (d[tv[i]] * sine[next] * s[previous]);
            }
        }
        double sum = 0;
        for (std::size_t v = 0; v < n; ++v)
            sum += w[v];
        for (std::size_t v = 0; v < n; ++v)
            w[v] /= sum;
    }
}

/// Median CPU time in seconds of the calling thread over `repeats` calls of `body` (after one
/// warm-up call). For one-thread runs it leaves out the time the thread waits for a core, so on
/// a loaded shared machine it is steadier than the wall time (which it never exceeds).
double median_thread_cpu_seconds(int repeats, const std::function<void()>& body) {
    auto now = [] {
        timespec t{};
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
        return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
    };
    body();
    std::vector<double> times;
    for (int r = 0; r < repeats; ++r) {
        const double start = now();
        body();
        times.push_back(now() - start);
    }
    return treecage::bench::median(times);
}

/// The value after `flag` in argv ("" when absent).
std::string option(int argc, char** argv, const char* flag) {
    for (int i = 1; i + 1 < argc; ++i)
        if (std::strcmp(argv[i], flag) == 0) return argv[i + 1];
    return "";
}

bool has_flag(int argc, char** argv, const char* flag) {
    for (int i = 1; i < argc; ++i)
        if (std::strcmp(argv[i], flag) == 0) return true;
    return false;
}

}  // namespace

int main(int argc, char** argv) {
    using namespace treecage;
    if (has_flag(argc, argv, "--help")) {
        std::printf(
            "usage: bench_mvc [--smoke] [--cage box|box-s4|sphere] [--points in|around] "
            "[--float-only]\n");
        return 0;
    }
    const bool smoke = bench::smoke_mode(argc, argv);
    const std::string only_cage = option(argc, argv, "--cage");
    const std::string only_points = option(argc, argv, "--points");
    const bool float_only = has_flag(argc, argv, "--float-only");
    if (!(only_cage.empty() || only_cage == "box" || only_cage == "box-s4" ||
          only_cage == "sphere") ||
        !(only_points.empty() || only_points == "in" || only_points == "around")) {
        std::fprintf(stderr, "bench_mvc: unknown --cage or --points value (see --help)\n");
        return 2;
    }
    const int repeats = smoke ? 1 : 5;
    const int all_threads = omp_get_max_threads();
    // Enough points for ~1e7 point·faces per run, weights up to ~40 MB.
    const double point_faces = smoke ? 2e4 : 1.6e7;

    std::printf("mean value coordinates: point·faces per second, median of %d runs\n", repeats);
    std::printf("goal: %.3g point·faces/s per core in float; %d threads available; load %s\n\n",
                goal_per_core, all_threads, bench::load_average().c_str());

    std::vector<double> float_one_thread_in_box;
    const char* cage_keys[] = {"box", "box-s4", "sphere"};
    const Cage cages[] = {subdivided_box(1), subdivided_box(4), sphere()};
    for (int which = 0; which < 3; ++which) {
        const Cage& cage = cages[which];
        if (!only_cage.empty() && only_cage != cage_keys[which]) continue;
        const std::size_t faces = cage.triangle_count();
        const std::vector<float> vertices(cage.vertices.begin(), cage.vertices.end());
        const Status valid =
            validate_cage(std::span<const float>(vertices), cage.triangles, cage.name);
        if (!valid.ok()) {
            std::fprintf(stderr, "%s\n", valid.error().message.c_str());
            return 1;
        }
        for (double margin : {0.0, 0.5}) {
            const char* where = margin == 0.0 ? "in box" : "around";
            if (!only_points.empty() && only_points != (margin == 0.0 ? "in" : "around")) continue;
            const auto count = static_cast<std::size_t>(point_faces / static_cast<double>(faces));
            const std::vector<double> points = random_points(cage, count, margin);
            const std::vector<float> points_float(points.begin(), points.end());
            std::vector<float> weights(count * cage.vertex_count());
            std::vector<double> weights_double(weights.size());
            const double work = static_cast<double>(count * faces);
            std::printf("%s, %zu vertices, %zu triangles, %zu points %s\n", cage.name.c_str(),
                        cage.vertex_count(), faces, count, where);

            MvcStats stats;
            auto run_float = [&](int threads) {
                return work / bench::median_seconds(repeats, [&] {
                           stats = mean_value_coordinates_with_stats(
                               points_float, vertices, cage.triangles, weights, threads);
                       });
            };
            auto run_double = [&](int threads) {
                return work / bench::median_seconds(repeats, [&] {
                           mean_value_coordinates(std::span<const double>(points),
                                                  std::span<const double>(cage.vertices),
                                                  cage.triangles, std::span<double>(weights_double),
                                                  threads);
                       });
            };
            const double float_one = run_float(1);
            const double float_one_cpu =
                work / median_thread_cpu_seconds(repeats, [&] {
                    (void)mean_value_coordinates_with_stats(points_float, vertices, cage.triangles,
                                                            weights, 1);
                });
            const double float_all = run_float(0);
            const MvcStats float_stats = stats;
            MvcStats portable_stats;
            const double portable_one = work / bench::median_seconds(repeats, [&] {
                                            portable_stats = mean_value_coordinates_with_stats(
                                                points_float, vertices, cage.triangles, weights, 1,
                                                MvcInstructionSet::portable);
                                        });
            const double double_one = float_only ? 0.0 : run_double(1);
            const double double_all = float_only ? 0.0 : run_double(0);
            const double reference = float_only ? 0.0 : work / bench::median_seconds(repeats, [&] {
                                                            reference_mean_value_coordinates(
                                                                points, cage, weights_double);
                                                        });
            if (margin == 0.0) float_one_thread_in_box.push_back(float_one);

            const std::string isa = float_stats.instruction_set;
            bench::report("  float " + isa + ", 1 thread", float_one, "pf/s");
            bench::report("  float " + isa + ", " + std::to_string(all_threads) + " threads",
                          float_all, "pf/s");
            bench::report("  float sse2 (portable), 1 thread", portable_one, "pf/s");
            bench::report("  float 1 thread / goal 7.5e7", float_one / goal_per_core, "x");
            bench::report("  float " + isa + ", 1 thread, per CPU second", float_one_cpu, "pf/s");
            bench::report("  float 1 thread per CPU second / goal", float_one_cpu / goal_per_core,
                          "x");
            if (!float_only) {
                bench::report("  double, 1 thread", double_one, "pf/s");
                bench::report("  double, " + std::to_string(all_threads) + " threads", double_all,
                              "pf/s");
                bench::report("  scalar double reference, 1 thread", reference, "pf/s");
                bench::report("  float 1 thread / scalar reference", float_one / reference, "x");
                bench::report("  double 1 thread / scalar reference", double_one / reference, "x");
            }
            bench::report("  points recomputed in double",
                          100.0 * static_cast<double>(float_stats.points_recomputed) /
                              static_cast<double>(count),
                          "%");
            bench::report(
                "  triangles computed in double per point",
                static_cast<double>(float_stats.triangles_in_double) / static_cast<double>(count),
                "");
            std::printf("\n");
        }
    }
    if (!float_one_thread_in_box.empty()) {
        double worst = 1e300;
        for (double rate : float_one_thread_in_box)
            worst = std::min(worst, rate);
        bench::report("lowest float 1-thread rate (in box) / goal", worst / goal_per_core, "x");
    }
    std::printf("load %s\n", bench::load_average().c_str());
    return 0;
}
