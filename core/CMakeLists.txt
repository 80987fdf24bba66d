# qdslam::core — all algorithms. Only OpenCV, Eigen, Ceres, TBB, yaml-cpp, spdlog here:
# no DDS, PCL, libcamera or V4L2 headers (DESIGN.md).
# Each module is its own static library (qdslam::base, qdslam::geometry, ...) so that a
# test or tool links only what it uses; qdslam::core bundles them all.
foreach(_m base geometry image features place map tracking mapping loop io eval dense pipeline)
  add_subdirectory(${_m})
endforeach()

add_library(qdslam_core INTERFACE)
add_library(qdslam::core ALIAS qdslam_core)
set_target_properties(qdslam_core PROPERTIES EXPORT_NAME core)
get_property(_mods GLOBAL PROPERTY QDSLAM_EXPORTED_TARGETS)
target_link_libraries(qdslam_core INTERFACE ${_mods})
