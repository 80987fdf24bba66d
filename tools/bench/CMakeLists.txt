qdslam_program(qdslam-bench SOURCES main.cpp ../run/run_outputs.cpp
  LIBS qdslam::pipeline qdslam::io qdslam::eval qdslam_synth CLI11::CLI11 nlohmann_json::nlohmann_json)
target_include_directories(qdslam-bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../run)
