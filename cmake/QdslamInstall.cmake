# install() rules and an exported CMake package: find_package(qdslam) gives qdslam::core etc.
include(CMakePackageConfigHelpers)
get_property(_targets GLOBAL PROPERTY QDSLAM_EXPORTED_TARGETS)
install(TARGETS qdslam_options ${_targets} qdslam_core EXPORT qdslamTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY core/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qdslam/core
        FILES_MATCHING PATTERN "*.hpp")
if(QDSLAM_BUILD_SERVER)
  # The public headers of qdslam::transport and qdslam::client (no DDS type in them).
  install(FILES transport/slam_topics.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qdslam/transport)
  install(DIRECTORY clients/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qdslam/clients
          FILES_MATCHING PATTERN "nav_client.hpp")
endif()
install(EXPORT qdslamTargets NAMESPACE qdslam:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qdslam)
configure_package_config_file(cmake/qdslamConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/qdslamConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qdslam)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/qdslamConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/qdslamConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/qdslamConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qdslam)
install(DIRECTORY config/ DESTINATION ${CMAKE_INSTALL_DATADIR}/qdslam/config)
