# DDS tests (transport, clients, interop). Every DDS test runs inside a private network namespace
# (run_in_netns.sh as the CTest launcher, via CROSSCOMPILING_EMULATOR, which gtest_discover_tests
# uses for discovery and for every test it adds), on top of the loopback-only participant setup.
set(QDSLAM_NETNS_LAUNCHER ${CMAKE_CURRENT_SOURCE_DIR}/run_in_netns.sh)
set(QDSLAM_NETNS_LAUNCHER ${QDSLAM_NETNS_LAUNCHER} PARENT_SCOPE)

# A separate process for the two-process tests: a scripted server or subscriber.
add_executable(qdslam_dds_peer dds_peer.cpp)
target_link_libraries(qdslam_dds_peer PRIVATE qdslam::options qdslam::transport CLI11::CLI11)

file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
add_executable(qdslam_transport_tests ${_srcs})
target_link_libraries(qdslam_transport_tests PRIVATE qdslam::options qdslam::transport qdslam::client qdslam::io
  nlohmann_json::nlohmann_json GTest::gtest_main)
target_include_directories(qdslam_transport_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(qdslam_transport_tests PRIVATE
  QDSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  QDSLAM_BINARY_DIR="${PROJECT_BINARY_DIR}"
  QDSLAM_DDS_PEER="$<TARGET_FILE:qdslam_dds_peer>"
  QDSLAM_CTL_EXE="$<TARGET_FILE:qdslam-ctl>"
  QDSLAM_ECHO_EXE="$<TARGET_FILE:qdslam-echo>"
  QDSLAM_RECORD_EXE="$<TARGET_FILE:qdslam-record>"
  QDSLAM_NAV_EXAMPLE_EXE="$<TARGET_FILE:qdslam-nav-example>")
add_dependencies(qdslam_transport_tests qdslam_dds_peer qdslam-ctl qdslam-echo qdslam-record qdslam-nav-example)
set_target_properties(qdslam_transport_tests PROPERTIES CROSSCOMPILING_EMULATOR ${QDSLAM_NETNS_LAUNCHER})
gtest_discover_tests(qdslam_transport_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 LABELS transport)
