# Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(mapping
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::map qdslam::geometry qdslam::base
  PRIVATE_DEPS Ceres::ceres)
