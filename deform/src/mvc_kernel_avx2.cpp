// The float kernel for AVX2 + FMA (8 lanes), chosen at run time; the rest of the build stays
// portable. Standard headers come before the target pragma so that no inline library code is
// compiled for AVX2 here (the linker could pick that copy for the whole program).

#include <cstdint>
#include <cstring>

#include "detail/mvc_kernel.hpp"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

#if defined(__clang__)
#pragma clang attribute push(__attribute__((target("avx2,fma"))), apply_to = function)
#else
#pragma GCC push_options
#pragma GCC target("avx2,fma")
#endif
#include "detail/mvc_kernel_impl.hpp"

#if defined(TREECAGE_HAVE_LIBMVEC)
// glibc's vector math library (libmvec, glibc >= 2.35): atan2 of 4 doubles with AVX2, ≤ 4 ulp
// (glibc's documented bound; 3 ulp measured); each lane's result depends only on that lane's
// inputs.
extern "C" __m256d _ZGVdN4vv_atan2(__m256d y, __m256d x);
#endif

namespace treecage::detail {
namespace {

struct Avx2 {
    static constexpr int width = 8;
    using V = float __attribute__((vector_size(32)));
    using M = std::int32_t __attribute__((vector_size(32)));
    static V fma(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
    static V sqrt(V v) { return _mm256_sqrt_ps(v); }
    static constexpr int dwidth = 4;
    using D = double __attribute__((vector_size(32)));
    static D sqrt(D v) { return _mm256_sqrt_pd(v); }
    static D atan2(D y, D x) {
#if defined(TREECAGE_HAVE_LIBMVEC)
        return _ZGVdN4vv_atan2(y, x);
#else
        for (int j = 0; j < dwidth; ++j)
            y[j] = __builtin_atan2(y[j], x[j]);
        return y;
#endif
    }
    static std::uint32_t lane_bits(M mask) {
        return static_cast<std::uint32_t>(_mm256_movemask_ps(reinterpret_cast<__m256>(mask)));
    }
};

std::uint32_t block(const MvcKernelCage& cage, const float* points, float* rows,
                    std::uint32_t valid, float* scratch, std::uint64_t& triangles_in_double) {
    return MvcKernel<Avx2>::block(cage, points, rows, valid, scratch, triangles_in_double);
}

}  // namespace
}  // namespace treecage::detail
#if defined(__clang__)
#pragma clang attribute pop
#else
#pragma GCC pop_options
#endif

namespace treecage::detail {

MvcKernelChoice mvc_kernel_avx2() {
    return {block, 8, "avx2+fma"};
}

MvcKernelChoice mvc_kernel_best() {
    static const MvcKernelChoice choice = [] {
        if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
            return mvc_kernel_avx2();
        return mvc_kernel_portable();
    }();
    return choice;
}

}  // namespace treecage::detail

#else

namespace treecage::detail {

MvcKernelChoice mvc_kernel_avx2() {
    return mvc_kernel_portable();
}

MvcKernelChoice mvc_kernel_best() {
    return mvc_kernel_portable();
}

}  // namespace treecage::detail

#endif
