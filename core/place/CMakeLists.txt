# Place recognition: bag-of-binary-words vocabulary over ORB descriptors and the keyframe
# inverted index. Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(place
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::features qdslam::base opencv_core)
