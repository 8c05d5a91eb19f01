#pragma once
// What every benchmark program shares: repeat-and-take-the-median timing, a memory-bandwidth
// triad measured in the same process (so results are ratios, not absolute times on a noisy
// shared machine), and the --smoke flag that runs a tiny size as a test.

#include <chrono>
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

namespace treecage::bench {

/// True when argv holds --smoke: run a tiny size once, to prove the program works.
bool smoke_mode(int argc, char** argv);

/// Median wall time in seconds of `repeats` calls of `body` (after one warm-up call).
double median_seconds(int repeats, const std::function<void()>& body);

/// Median of the values (copy; the input is left as it is).
double median(std::vector<double> values);

/// Sustained memory bandwidth in bytes/s of a STREAM-style triad a[i] = b[i] + s·c[i] over
/// arrays of `bytes_per_array` each, run on `threads` threads (0 = all), median of `repeats`.
double triad_bandwidth(std::size_t bytes_per_array, int threads, int repeats);

/// The machine's load averages over 1, 5 and 15 minutes, "4.35 4.58 6.24" (from /proc/loadavg;
/// empty where there is none), printed beside every figure so a reader can judge the noise.
std::string load_average();

/// Prints "name: value unit" aligned, for the benchmark reports.
void report(const std::string& name, double value, const std::string& unit);

}  // namespace treecage::bench
