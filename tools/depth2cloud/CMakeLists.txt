qdslam_program(qdslam-depth2cloud SOURCES main.cpp
  LIBS qdslam::io qdslam::geometry CLI11::CLI11 opencv_core opencv_imgcodecs)
