# treecage::deform — mean value coordinates, cages from the branch hierarchy, binding, and the
# per-frame deformer. Pure math on spans: no I/O, no GL, no Embree.
file(GLOB deform_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
treecage_module(NAME deform
    SOURCES ${deform_sources}
    PUBLIC_DEPS treecage::model
    PRIVATE_DEPS OpenMP::OpenMP_CXX Eigen3::Eigen)

# The mean value coordinate kernel's double fallback takes atan2 of 2 or 4 doubles at a time from
# glibc's vector math library (libmvec, x86-64, glibc >= 2.35) when it links; otherwise it calls
# the scalar atan2 lane by lane (same formula, slower).
include(CheckCXXSourceCompiles)
set(CMAKE_REQUIRED_LIBRARIES mvec)
check_cxx_source_compiles("
#include <emmintrin.h>
extern \"C\" __m128d _ZGVbN2vv_atan2(__m128d, __m128d);
int main() {
    const __m128d one = _mm_set1_pd(1.0);
    return _mm_cvtsd_f64(_ZGVbN2vv_atan2(one, one)) > 0.0 ? 0 : 1;
}" TREECAGE_HAVE_LIBMVEC)
unset(CMAKE_REQUIRED_LIBRARIES)
if(TREECAGE_HAVE_LIBMVEC)
    target_compile_definitions(treecage_deform PRIVATE TREECAGE_HAVE_LIBMVEC=1)
    target_link_libraries(treecage_deform PRIVATE mvec)
endif()
