# `cmake --install build --prefix P`: headers, the library, the CLI, the shipped weights (found by
# the installed library under P/share/mapglue/weights) and the CMake package for find_package(mapglue).
include(CMakePackageConfigHelpers)

set(MAPGLUE_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/mapglue)

install(TARGETS mapglue EXPORT mapglueTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS mapglue_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${CMAKE_SOURCE_DIR}/src/mapglue DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.h")
file(GLOB MAPGLUE_SHIPPED_WEIGHTS ${CMAKE_SOURCE_DIR}/weights/*.safetensors ${CMAKE_SOURCE_DIR}/weights/*.md)
install(FILES ${MAPGLUE_SHIPPED_WEIGHTS} DESTINATION ${CMAKE_INSTALL_DATADIR}/mapglue/weights)

install(EXPORT mapglueTargets NAMESPACE mapglue:: DESTINATION ${MAPGLUE_CMAKE_DIR})
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/mapglueConfig.cmake.in
                              ${CMAKE_BINARY_DIR}/mapglueConfig.cmake INSTALL_DESTINATION ${MAPGLUE_CMAKE_DIR}
                              PATH_VARS CMAKE_INSTALL_DATADIR)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/mapglueConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/mapglueConfig.cmake ${CMAKE_BINARY_DIR}/mapglueConfigVersion.cmake
        DESTINATION ${MAPGLUE_CMAKE_DIR})
