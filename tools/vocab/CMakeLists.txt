# qdslam-vocab: trains, describes and benchmarks the place-recognition vocabulary (core/place).
qdslam_program(qdslam-vocab
  SOURCES main.cpp images.cpp train_command.cpp bench_command.cpp
  LIBS qdslam::place qdslam::features qdslam::image qdslam::tracking qdslam::io CLI11::CLI11 opencv_imgcodecs)
