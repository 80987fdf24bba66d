# Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(eval
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::base qdslam::geometry TBB::tbb nlohmann_json::nlohmann_json opencv_core opencv_imgproc)
