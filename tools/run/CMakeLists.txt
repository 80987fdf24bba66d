qdslam_program(qdslam-run SOURCES main.cpp run_outputs.cpp
  LIBS qdslam::pipeline qdslam::io qdslam::eval CLI11::CLI11 nlohmann_json::nlohmann_json)
