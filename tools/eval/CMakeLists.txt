qdslam_program(qdslam-eval
  SOURCES main.cpp traj_command.cpp cloud_command.cpp points_command.cpp consistency_command.cpp masks_command.cpp plots.cpp plot_axes.cpp
  LIBS qdslam::eval qdslam::io qdslam::pipeline CLI11::CLI11 nlohmann_json::nlohmann_json opencv_core opencv_imgproc
       opencv_imgcodecs)
# consistency densifies the map: its plugins are loaded at run time.
get_property(_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
if(_plugins)
  add_dependencies(qdslam-eval ${_plugins})
endif()
