# Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(features
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::base opencv_core opencv_imgproc opencv_features2d
  PRIVATE_DEPS TBB::tbb)
# FAST's generic vectors are emulated lane by lane through calls without optimisation (-O0): a
# debug (ASan) build would take minutes per frame. It is optimised in every build type.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/fast.cpp PROPERTIES COMPILE_OPTIONS "$<$<CONFIG:Debug>:-O2>")
