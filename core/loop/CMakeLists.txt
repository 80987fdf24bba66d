# Loop closing: place-recognition candidates, Sim3 verification, essential-graph optimisation and
# global BA, run on local mapping's thread. Above mapping (it fuses and bundle-adjusts with
# mapping's operations), below pipeline (which wires it after local mapping).
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(loop
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::mapping qdslam::place qdslam::map qdslam::features qdslam::geometry qdslam::base
  PRIVATE_DEPS Ceres::ceres)
