# Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(map
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::base qdslam::geometry qdslam::features opencv_core opencv_imgcodecs
  PRIVATE_DEPS TBB::tbb)
