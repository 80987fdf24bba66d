qdslam_module(base
  SOURCES log.cpp
  PUBLIC_DEPS yaml-cpp spdlog::spdlog fmt::fmt)
