# qdslam::core — all algorithms. Only OpenCV, Eigen, Ceres, TBB, yaml-cpp, spdlog here:
# no DDS, PCL, libcamera or V4L2 headers (DESIGN.md).
# Each module is its own static library (qdslam::base, qdslam::geometry, ...) so that a
# test or tool links only what it uses; qdslam::core bundles them all.
# The modules, lowest first, are those named in module_order.txt (the one place they are listed;
# scripts/check-includes enforces the order and that every directory is named there).
file(STRINGS ${CMAKE_CURRENT_SOURCE_DIR}/module_order.txt _levels REGEX "^[a-z]")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/module_order.txt)
foreach(_level ${_levels})
  string(REGEX REPLACE "[ \t]+" ";" _mods_of_level "${_level}")
  foreach(_m ${_mods_of_level})
    add_subdirectory(${_m})
  endforeach()
endforeach()

add_library(qdslam_core INTERFACE)
add_library(qdslam::core ALIAS qdslam_core)
set_target_properties(qdslam_core PROPERTIES EXPORT_NAME core)
get_property(_mods GLOBAL PROPERTY QDSLAM_EXPORTED_TARGETS)
target_link_libraries(qdslam_core INTERFACE ${_mods})
