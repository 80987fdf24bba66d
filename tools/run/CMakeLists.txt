qdslam_program(qdslam-run SOURCES main.cpp run_outputs.cpp
  LIBS qdslam::pipeline qdslam::io qdslam::eval CLI11::CLI11 nlohmann_json::nlohmann_json)
# qdslam-run loads the densifier's plugins at start: build them with it.
get_property(_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
if(_plugins)
  add_dependencies(qdslam-run ${_plugins})
endif()
