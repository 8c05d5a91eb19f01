#pragma once
// The vectorised float mean value coordinate kernel: W points at a time, one per SIMD lane.
// One implementation (mvc_kernel_impl.hpp) is compiled once per instruction set, each in its
// own translation unit; mean_value_coordinates.cpp picks one at run time.

#include <cstdint>
#include <vector>

namespace treecage::detail {

/// Per-cage data for the kernel, in float, in units where the cage's centre is the origin and
/// its bounding-box diagonal is 1. Built once per call from MvcCage; the pointers point into
/// arrays owned by the caller.
struct MvcKernelCage {
    std::uint32_t vertex_count = 0, edge_count = 0, triangle_count = 0;
    const float* vertices = nullptr;  ///< #C×3
    /// #E×12 per edge j→k: P = pⱼ×pₖ (3), E = pₖ−pⱼ (3), S = pⱼ+pₖ (3), pⱼ·pₖ, |P|, |E|.
    /// Cₑ = aⱼ×aₖ = P − x×E and aⱼ·aₖ = pⱼ·pₖ − x·S + x·x, with aᵢ = pᵢ − x: cancellation-free
    /// when x is far from the edge, unlike forming aⱼ, aₖ first.
    const float* edges = nullptr;
    /// #T×12 per triangle: N = (p₁−p₀)×(p₂−p₀) (3), N·p₀, tolerance·|N|, the three edge signs
    /// (±1), the three corner vertex indices and the three edge indices as float bit patterns.
    const float* triangles = nullptr;
    /// The same cage in double (same units), for the (point, triangle) pairs that float cannot
    /// resolve. #E×12 per edge j→k: P = pⱼ×pₖ (3), pⱼ·pₖ, E = pₖ−pⱼ (3), 0, S = pⱼ+pₖ (3), 0.
    const double* edges_double = nullptr;
    /// #T×12 per triangle: N (3), 0, p₀ (3), 0, the three edge signs (±1), 0.
    const double* triangles_double = nullptr;
    /// A triangle whose float contribution to a point may be off by more than this (estimated
    /// from the rounding of each term, relative to the point's total weight) is computed in
    /// double for that point (such triangles are nearly edge-on from the point).
    float triangle_accuracy_target = 0;
    /// A point whose remaining float triangles may together be off by more than this is
    /// recomputed entirely by the exact double path.
    float point_accuracy_target = 0;
};

inline constexpr int mvc_edge_stride = 12;
inline constexpr int mvc_triangle_stride = 16;
inline constexpr int mvc_edge_double_stride = 12;
inline constexpr int mvc_triangle_double_stride = 12;

struct MvcCage;

/// The arrays an MvcKernelCage points into, and the cage itself.
struct MvcKernelTables {
    std::vector<float> vertices, edges, triangles;
    std::vector<double> edges_double, triangles_double;
    MvcKernelCage cage;
};

/// Builds the kernel's tables from the double per-cage data.
void build_mvc_kernel_tables(const MvcCage& cage, float triangle_accuracy_target,
                             float point_accuracy_target, MvcKernelTables& tables);

/// Computes W points' weights. points: 3×W floats (W x's, then W y's, then W z's), in kernel
/// units. rows: `valid` rows of #C floats (stride #C) receive the normalised weights of the first
/// `valid` lanes. scratch: mvc_kernel_scratch_floats(cage, width) floats, 64-byte aligned,
/// zero-filled before the first call and then passed unchanged to the next calls (the kernel
/// leaves its lane masks zero for them). Returns a bit per
/// lane (of the first `valid`) whose weights must be recomputed by the exact path: on or within
/// tolerance of a triangle's plane, or where float rounding could exceed the accuracy target.
/// triangles_in_double is incremented by the number of (point, triangle) pairs computed in double
/// (batched, several pairs per SIMD instruction in double).
using MvcBlockKernel = std::uint32_t (*)(const MvcKernelCage& cage, const float* points,
                                         float* rows, std::uint32_t valid, float* scratch,
                                         std::uint64_t& triangles_in_double);

struct MvcKernelChoice {
    MvcBlockKernel kernel;
    int width;         ///< lanes per call
    const char* name;  ///< instruction set, for reports
};

/// Floats of scratch a kernel of `width` lanes needs for this cage: per lane, the float pass's
/// #C + 8·#E + 5·#T floats, then the double pass's 4·#E + 8 doubles and #E + 1 entries; then #E
/// lane masks.
inline std::uint64_t mvc_kernel_scratch_floats(const MvcKernelCage& cage, int width) {
    return static_cast<std::uint64_t>(width) *
               (cage.vertex_count + 17u * cage.edge_count + 5u * cage.triangle_count + 17u) +
           cage.edge_count;
}

MvcKernelChoice mvc_kernel_portable();  ///< SSE2 on x86-64, plain vector code elsewhere
MvcKernelChoice mvc_kernel_avx2();      ///< AVX2 + FMA, 8 lanes; x86-64 only
/// The best kernel this CPU runs: AVX2+FMA when present, else the portable one.
MvcKernelChoice mvc_kernel_best();

}  // namespace treecage::detail
