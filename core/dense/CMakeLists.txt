# qdslam::dense — neighbourhood graph, epipolar search, propagation, fusion, post-processing
# driver and the plugin interfaces + registry (the plugins themselves live in plugins/).
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(dense
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::base qdslam::geometry qdslam::features qdslam::map TBB::tbb ${CMAKE_DL_LIBS})
# Where the registry looks for plugins besides QDSLAM_PLUGIN_PATH: the install directory, and
# the build tree's plugin directory so that tests and uninstalled tools find them.
target_compile_definitions(qdslam_dense PRIVATE
  QDSLAM_PLUGIN_INSTALL_DIR="${CMAKE_INSTALL_FULL_LIBDIR}/qdslam/plugins"
  QDSLAM_PLUGIN_BUILD_DIR="${PROJECT_BINARY_DIR}/plugins")
