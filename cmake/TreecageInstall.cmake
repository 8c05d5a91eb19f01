include(CMakePackageConfigHelpers)
install(EXPORT treecageTargets NAMESPACE treecage::
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/treecage)
configure_package_config_file(${CMAKE_CURRENT_LIST_DIR}/treecageConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/treecageConfig.cmake
    INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/treecage)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/treecageConfigVersion.cmake
    COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/treecageConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/treecageConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/treecage)
