# Sources are globbed so that new files join the module without editing this list.
# mapping: the tracker runs global BA after two-view initialisation.
# place: relocalisation ranks keyframes by bag-of-words similarity.
# TBB: the projection search runs its candidates in parallel.
# calib3d: the two-view initialiser estimates H / F and decomposes them with OpenCV.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(tracking
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::map qdslam::mapping qdslam::place qdslam::image qdslam::geometry qdslam::features qdslam::base
  PRIVATE_DEPS opencv_calib3d TBB::tbb)
