# qdslam-bench-dense: densifier timings and accuracy on a synthetic sequence with GT poses.
qdslam_program(qdslam-bench-dense SOURCES main.cpp
  LIBS qdslam::dense qdslam::pipeline qdslam::eval qdslam::io qdslam::tracking qdslam::mapping qdslam_synth
       CLI11::CLI11 nlohmann_json::nlohmann_json)
# The matcher plugins are loaded at run time from the build tree.
if(TARGET qdslam_plugin_ncc)
  add_dependencies(qdslam-bench-dense qdslam_plugin_ncc)
endif()
