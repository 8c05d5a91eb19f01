// The float kernel for any x86-64 (SSE2, 4 lanes) or, elsewhere, plain GCC vector code.

#include <cmath>
#include <cstdint>
#include <cstring>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "detail/mvc_kernel_impl.hpp"

#if defined(__SSE2__) && defined(TREECAGE_HAVE_LIBMVEC)
// glibc's vector math library (libmvec, glibc >= 2.35): atan2 of 2 doubles with SSE2, ≤ 4 ulp
// (glibc's documented bound; 2 ulp measured); each lane's result depends only on that lane's
// inputs.
extern "C" __m128d _ZGVbN2vv_atan2(__m128d y, __m128d x);
#define TREECAGE_MVC_VECTOR_ATAN2 1
#endif

namespace treecage::detail {
namespace {

struct Portable {
    static constexpr int width = 4;
    using V = float __attribute__((vector_size(16)));
    using M = std::int32_t __attribute__((vector_size(16)));
    static V fma(V a, V b, V c) { return a * b + c; }  // no FMA here: two roundings
    static std::uint32_t lane_bits(M mask) {
#if defined(__SSE2__)
        return static_cast<std::uint32_t>(_mm_movemask_ps(reinterpret_cast<__m128>(mask)));
#else
        std::uint32_t bits = 0;
        for (int l = 0; l < width; ++l)
            if (mask[l]) bits |= 1u << l;
        return bits;
#endif
    }
    static V sqrt(V v) {
#if defined(__SSE2__)
        return _mm_sqrt_ps(v);
#else
        for (int l = 0; l < width; ++l)
            v[l] = std::sqrt(v[l]);
        return v;
#endif
    }
    static constexpr M lane_bit = {1, 2, 4, 8};  ///< lane l: 1 << l
    static constexpr int dwidth = 2;
    using D = double __attribute__((vector_size(16)));
    static D sqrt(D v) {
#if defined(__SSE2__)
        return _mm_sqrt_pd(v);
#else
        for (int j = 0; j < dwidth; ++j)
            v[j] = std::sqrt(v[j]);
        return v;
#endif
    }
    /// v with lanes 2h, 2h + 1 replaced by d rounded to float (h = 0 or 1).
    static V insert_floats(V v, D d, int h) {
        for (int j = 0; j < dwidth; ++j)
            v[2 * h + j] = static_cast<float>(d[j]);
        return v;
    }
    /// The 4 columns of 2 records of 4 doubles, each column 2 doubles (two 2×2 transposes).
    static void columns(const double* const* records, D (&out)[4]) {
        for (int half = 0; half < 2; ++half) {
            D r0, r1;
            std::memcpy(&r0, records[0] + 2 * half, sizeof r0);
            std::memcpy(&r1, records[1] + 2 * half, sizeof r1);
            out[2 * half] = D{r0[0], r1[0]};
            out[2 * half + 1] = D{r0[1], r1[1]};
        }
    }
    /// The inverse of columns: lane j of the 4 columns into records[j].
    static void store_records(const D (&columns)[4], double* const* records) {
        for (int j = 0; j < 2; ++j)
            for (int c = 0; c < 4; ++c)
                records[j][c] = columns[c][j];
    }
    static D atan2(D y, D x) {
#if defined(TREECAGE_MVC_VECTOR_ATAN2)
        return _ZGVbN2vv_atan2(y, x);
#else
        for (int j = 0; j < dwidth; ++j)
            y[j] = std::atan2(y[j], x[j]);
        return y;
#endif
    }
};

std::uint32_t block(const MvcKernelCage& cage, const float* points, float* rows,
                    std::uint32_t valid, float* scratch, std::uint64_t& triangles_in_double) {
    return MvcKernel<Portable>::block(cage, points, rows, valid, scratch, triangles_in_double);
}

}  // namespace

MvcKernelChoice mvc_kernel_portable() {
#if defined(__SSE2__)
    return {block, Portable::width, "sse2"};
#else
    return {block, Portable::width, "portable"};
#endif
}

}  // namespace treecage::detail
