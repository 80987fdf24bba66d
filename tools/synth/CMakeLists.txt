# qdslam-synth: the synthetic laparoscopy generator (library + program). The library is also
# used by the synth tests and can be by integration tests that need scenes with ground truth.
add_library(qdslam_synth STATIC
  camera_model.cpp
  clinical.cpp
  compression.cpp
  events.cpp
  glints.cpp
  instruments.cpp
  rasterizer.cpp
  renderer.cpp
  renderer_effects.cpp
  scene.cpp
  sequence.cpp
  shading.cpp
  texture.cpp
  trajectory.cpp
  writer.cpp)
target_include_directories(qdslam_synth PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(qdslam_synth
  PUBLIC qdslam::io qdslam::geometry qdslam::base opencv_core opencv_imgproc opencv_imgcodecs opencv_videoio TBB::tbb Eigen3::Eigen
  PRIVATE qdslam::options)
# Value-safe (unlike -ffast-math, results stay IEEE and deterministic): without errno and FP-trap
# semantics sqrt is one instruction and the batched shading loops vectorise, ~25% of frame time.
target_compile_options(qdslam_synth PRIVATE -fno-math-errno -fno-trapping-math)

qdslam_program(qdslam-synth SOURCES main.cpp LIBS qdslam_synth CLI11::CLI11)
