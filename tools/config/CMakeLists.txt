qdslam_program(qdslam-config SOURCES main.cpp LIBS qdslam::pipeline CLI11::CLI11)
