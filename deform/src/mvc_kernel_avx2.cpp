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
    static constexpr M lane_bit = {1, 2, 4, 8, 16, 32, 64, 128};  ///< lane l: 1 << l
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
    /// v with lanes 4h..4h+3 replaced by d rounded to float (h = 0 or 1).
    static V insert_floats(V v, D d, int h) {
        const __m128 f = _mm256_cvtpd_ps(d);
        return h == 0 ? _mm256_insertf128_ps(v, f, 0) : _mm256_insertf128_ps(v, f, 1);
    }
    /// The 4 columns of 4 records of 4 doubles (a 4×4 transpose).
    static void columns(const double* const* records, D (&out)[4]) {
        const __m256d r0 = _mm256_loadu_pd(records[0]), r1 = _mm256_loadu_pd(records[1]);
        const __m256d r2 = _mm256_loadu_pd(records[2]), r3 = _mm256_loadu_pd(records[3]);
        const __m256d t0 = _mm256_unpacklo_pd(r0, r1), t1 = _mm256_unpackhi_pd(r0, r1);
        const __m256d t2 = _mm256_unpacklo_pd(r2, r3), t3 = _mm256_unpackhi_pd(r2, r3);
        out[0] = _mm256_permute2f128_pd(t0, t2, 0x20);
        out[1] = _mm256_permute2f128_pd(t1, t3, 0x20);
        out[2] = _mm256_permute2f128_pd(t0, t2, 0x31);
        out[3] = _mm256_permute2f128_pd(t1, t3, 0x31);
    }
    /// The inverse of columns: lane j of the 4 columns into records[j].
    static void store_records(const D (&columns)[4], double* const* records) {
        const __m256d t0 = _mm256_unpacklo_pd(columns[0], columns[1]);
        const __m256d t1 = _mm256_unpackhi_pd(columns[0], columns[1]);
        const __m256d t2 = _mm256_unpacklo_pd(columns[2], columns[3]);
        const __m256d t3 = _mm256_unpackhi_pd(columns[2], columns[3]);
        _mm256_storeu_pd(records[0], _mm256_permute2f128_pd(t0, t2, 0x20));
        _mm256_storeu_pd(records[1], _mm256_permute2f128_pd(t1, t3, 0x20));
        _mm256_storeu_pd(records[2], _mm256_permute2f128_pd(t0, t2, 0x31));
        _mm256_storeu_pd(records[3], _mm256_permute2f128_pd(t1, t3, 0x31));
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
