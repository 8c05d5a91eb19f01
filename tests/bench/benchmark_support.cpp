#include "benchmark_support.hpp"

#include <omp.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>

namespace treecage::bench {

bool smoke_mode(int argc, char** argv) {
    for (int i = 1; i < argc; ++i)
        if (std::strcmp(argv[i], "--smoke") == 0) return true;
    return false;
}

double median(std::vector<double> values) {
    if (values.empty()) return 0.0;
    std::sort(values.begin(), values.end());
    const std::size_t mid = values.size() / 2;
    return values.size() % 2 ? values[mid] : 0.5 * (values[mid - 1] + values[mid]);
}

double median_seconds(int repeats, const std::function<void()>& body) {
    body();
    std::vector<double> times;
    for (int r = 0; r < repeats; ++r) {
        const auto start = std::chrono::steady_clock::now();
        body();
        times.push_back(
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    }
    return median(times);
}

double triad_bandwidth(std::size_t bytes_per_array, int threads, int repeats) {
    const std::size_t n = bytes_per_array / sizeof(float);
    std::unique_ptr<float[]> a(new float[n]), b(new float[n]), c(new float[n]);
    const int thread_count = threads > 0 ? threads : omp_get_max_threads();
#pragma omp parallel for schedule(static) num_threads(thread_count)
    for (std::size_t i = 0; i < n; ++i) {
        a[i] = 0.0f;
        b[i] = 1.0f;
        c[i] = 2.0f;
    }
    const float s = 0.5f;
    float* pa = a.get();
    const float* pb = b.get();
    const float* pc = c.get();
    const double seconds = median_seconds(repeats, [&] {
#pragma omp parallel for schedule(static) num_threads(thread_count)
        for (std::size_t i = 0; i < n; ++i)
            pa[i] = pb[i] + s * pc[i];
    });
    return 3.0 * static_cast<double>(n * sizeof(float)) / seconds;
}

void report(const std::string& name, double value, const std::string& unit) {
    std::printf("%-48s %14.4g %s\n", name.c_str(), value, unit.c_str());
}

std::string load_average() {
    std::ifstream in("/proc/loadavg");
    std::string one, five, fifteen;
    in >> one >> five >> fifteen;
    return in ? one + " " + five + " " + fifteen : std::string();
}

}  // namespace treecage::bench
