qdslam_program(qdslam-postprocess SOURCES main.cpp
  LIBS qdslam::pipeline qdslam::dense qdslam::io CLI11::CLI11 nlohmann_json::nlohmann_json TBB::tbb)
get_property(_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
if(_plugins)
  add_dependencies(qdslam-postprocess ${_plugins})
endif()
