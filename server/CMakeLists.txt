# qdslam-server: capture sources (dataset/video, V4L2, libcamera), the stage graph on TBB, the
# command topic, the OpenIGTLink endpoint, signals and sd_notify. qdslam_server_core holds everything but the DDS sink and
# main(), so that the unit tests run without DDS; qdslam-server adds qdslam::transport.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBCAMERA REQUIRED IMPORTED_TARGET libcamera)

file(GLOB _server_sources CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/sources/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/pipeline/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/integrations/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/daemon/*.cpp)
list(REMOVE_ITEM _server_sources
  ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/transport_sink.cpp)

# The browser view (HTTP + WebSocket on Boost.Beast, header-only from Debian's libboost-dev; the
# page in integrations/viewer/web, three.js from libjs-three at run time): its own library, so that
# qdslam-view serves an offline run without the capture sources, and Beast's compile cost stays in
# viewer_server.cpp.
file(GLOB _viewer_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integrations/viewer/*.cpp)
add_library(qdslam_viewer STATIC ${_viewer_sources})
target_include_directories(qdslam_viewer PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(qdslam_viewer
  PUBLIC qdslam::base qdslam::geometry opencv_core Threads::Threads
  PRIVATE qdslam::options Boost::headers nlohmann_json::nlohmann_json opencv_imgproc opencv_imgcodecs)
target_compile_definitions(qdslam_viewer PRIVATE
  QDSLAM_VIEWER_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/integrations/viewer/web"
  QDSLAM_VIEWER_INSTALL_SUBDIR="${CMAKE_INSTALL_DATADIR}/qdslam/viewer")
install(DIRECTORY integrations/viewer/web/ DESTINATION ${CMAKE_INSTALL_DATADIR}/qdslam/viewer)

# Not exported (qdslam_module): it links libcamera and is only for the server and its tests.
add_library(qdslam_server_core STATIC ${_server_sources})
add_library(qdslam::server_core ALIAS qdslam_server_core)
target_include_directories(qdslam_server_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(qdslam_server_core
  PUBLIC qdslam::pipeline qdslam::io qdslam::dense qdslam_viewer TBB::tbb Threads::Threads
  PRIVATE qdslam::options PkgConfig::LIBCAMERA opencv_imgcodecs qdslam_openigtlink)

qdslam_program(qdslam-server SOURCES main.cpp transport_sink.cpp
  LIBS qdslam::server_core qdslam::transport CLI11::CLI11)

install(FILES qdslam-server.service DESTINATION ${CMAKE_INSTALL_DATADIR}/qdslam)

# qdslam-bench-stall: tracking latency with no / a normal / a stalled / a killed subscriber.
qdslam_program(qdslam-bench-stall SOURCES bench/bench_stall.cpp transport_sink.cpp
  LIBS qdslam::server_core qdslam::transport CLI11::CLI11 nlohmann_json::nlohmann_json)

# qdslam-bench-server: a recording replayed through the pipeline, paced, N runs: the final cloud's
# delay, the published cloud's lag, CPU per pair and per stage, tracking times, accuracy.
qdslam_program(qdslam-bench-server SOURCES bench/bench_server.cpp
  LIBS qdslam::server_core qdslam::eval CLI11::CLI11 nlohmann_json::nlohmann_json)

# qdslam-bench-igtl: pose latency, 1M-point cloud delivery and tracking with a stalled client,
# for the OpenIGTLink endpoint (a client on the OpenIGTLink library).
qdslam_program(qdslam-bench-igtl SOURCES bench/bench_igtl.cpp
  LIBS qdslam::server_core qdslam_openigtlink CLI11::CLI11 nlohmann_json::nlohmann_json)

# qdslam-view: the browser view of an offline run (qdslam-run's output folder).
qdslam_program(qdslam-view SOURCES view/view_main.cpp
  LIBS qdslam_viewer qdslam::io qdslam::map CLI11::CLI11 nlohmann_json::nlohmann_json)

# qdslam-bench-viewer: pose latency, 1M-point cloud delivery and tracking with a stalled browser,
# for the browser view's server (a WebSocket client on Beast).
qdslam_program(qdslam-bench-viewer SOURCES bench/bench_viewer.cpp
  LIBS qdslam::server_core qdslam_viewer Boost::headers CLI11::CLI11 nlohmann_json::nlohmann_json)
