qdslam_program(qdslam-eval
  SOURCES main.cpp traj_command.cpp cloud_command.cpp points_command.cpp plots.cpp plot_axes.cpp
  LIBS qdslam::eval qdslam::io CLI11::CLI11 nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs)
