# qdslam-synth: the synthetic laparoscopy generator (library + program). The library is also
# used by the synth tests and can be by integration tests that need scenes with ground truth.
add_library(qdslam_synth STATIC
  camera_model.cpp
  shading.cpp
  rasterizer.cpp
  renderer.cpp
  scene.cpp
  sequence.cpp
  texture.cpp
  trajectory.cpp
  writer.cpp)
target_include_directories(qdslam_synth PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(qdslam_synth
  PUBLIC qdslam::io qdslam::geometry qdslam::base opencv_core opencv_imgproc opencv_imgcodecs TBB::tbb Eigen3::Eigen
  PRIVATE qdslam::options)

qdslam_program(qdslam-synth SOURCES main.cpp LIBS qdslam_synth CLI11::CLI11)
