qdslam_program(qdslam-plugins SOURCES main.cpp LIBS qdslam::dense CLI11::CLI11 nlohmann_json::nlohmann_json)
# Listing the build tree's plugins is the point of running it uninstalled: build them with it.
get_property(_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
if(_plugins)
  add_dependencies(qdslam-plugins ${_plugins})
endif()
