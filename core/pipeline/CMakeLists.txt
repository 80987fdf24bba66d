qdslam_module(pipeline
  SOURCES system_config.cpp
  PUBLIC_DEPS qdslam::base)
