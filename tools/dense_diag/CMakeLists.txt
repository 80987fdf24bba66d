# qdslam-dense-diag: per-pair densification error and coverage against GT depth (synthetic data).
qdslam_program(qdslam-dense-diag SOURCES main.cpp
  LIBS qdslam::dense qdslam::pipeline qdslam::io qdslam::tracking qdslam::mapping
       CLI11::CLI11 nlohmann_json::nlohmann_json opencv_imgcodecs opencv_imgproc)
if(TARGET qdslam_plugin_ncc)
  add_dependencies(qdslam-dense-diag qdslam_plugin_ncc)
endif()
