# Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(io
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::base qdslam::geometry opencv_core opencv_imgproc opencv_imgcodecs opencv_videoio)
# MCAP recordings compress their chunks with zstd (Debian's libzstd-dev; no CMake package).
find_library(QDSLAM_ZSTD_LIBRARY zstd REQUIRED)
find_path(QDSLAM_ZSTD_INCLUDE_DIR zstd.h REQUIRED)
target_link_libraries(qdslam_io PRIVATE ${QDSLAM_ZSTD_LIBRARY})
target_include_directories(qdslam_io SYSTEM PRIVATE ${QDSLAM_ZSTD_INCLUDE_DIR})
# PNG frames are inflated with libdeflate (Debian's libdeflate-dev; no CMake package): png_decode.hpp.
find_library(QDSLAM_DEFLATE_LIBRARY deflate REQUIRED)
find_path(QDSLAM_DEFLATE_INCLUDE_DIR libdeflate.h REQUIRED)
target_link_libraries(qdslam_io PRIVATE ${QDSLAM_DEFLATE_LIBRARY})
target_include_directories(qdslam_io SYSTEM PRIVATE ${QDSLAM_DEFLATE_INCLUDE_DIR})
