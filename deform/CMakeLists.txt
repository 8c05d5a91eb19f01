# treecage::deform — mean value coordinates, cages from the branch hierarchy, binding, and the
# per-frame deformer. Pure math on spans: no I/O, no GL, no Embree.
file(GLOB deform_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
treecage_module(NAME deform
    SOURCES ${deform_sources}
    PUBLIC_DEPS treecage::model
    PRIVATE_DEPS OpenMP::OpenMP_CXX Eigen3::Eigen)
