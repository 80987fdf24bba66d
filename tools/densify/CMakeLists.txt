qdslam_program(qdslam-densify SOURCES main.cpp pair_mode.cpp map_mode.cpp
  LIBS qdslam::pipeline qdslam::io qdslam::eval CLI11::CLI11 nlohmann_json::nlohmann_json opencv_imgcodecs)
# The densifier's plugins are loaded at run time: build them with the tool.
get_property(_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
if(_plugins)
  add_dependencies(qdslam-densify ${_plugins})
endif()
