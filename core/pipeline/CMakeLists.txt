# Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(pipeline
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::base qdslam::tracking qdslam::mapping qdslam::loop qdslam::dense Threads::Threads)
