# qdslam-server end to end: the real program on a small synthetic sequence, a DDS subscriber in the
# test process, everything inside a private network namespace (run_in_netns.sh, from
# tests/transport) on the loopback-only participant setup. Every process stops by itself.
add_executable(qdslam_server_e2e_tests server_e2e_test.cpp)
target_link_libraries(qdslam_server_e2e_tests PRIVATE qdslam::options qdslam::transport qdslam::io qdslam::map
  qdslam_synth qdslam_openigtlink nlohmann_json::nlohmann_json GTest::gtest_main)
target_include_directories(qdslam_server_e2e_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests ${PROJECT_SOURCE_DIR})
target_compile_definitions(qdslam_server_e2e_tests PRIVATE
  QDSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  QDSLAM_BINARY_DIR="${PROJECT_BINARY_DIR}"
  QDSLAM_SERVER_EXE="$<TARGET_FILE:qdslam-server>"
  QDSLAM_RECORD_EXE="$<TARGET_FILE:qdslam-record>"
  QDSLAM_VIEW_EXE="$<TARGET_FILE:qdslam-view>"
  QDSLAM_NODE_EXE="${QDSLAM_NODE}")
get_property(_qdslam_e2e_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
add_dependencies(qdslam_server_e2e_tests qdslam-server qdslam-record qdslam-view ${_qdslam_e2e_plugins})
set_target_properties(qdslam_server_e2e_tests PROPERTIES CROSSCOMPILING_EMULATOR ${QDSLAM_NETNS_LAUNCHER})
# Under ThreadSanitizer the server runs about ten times slower; the test's own bounds grow with it.
set(_qdslam_e2e_timeout 180)
if(QDSLAM_SANITIZE STREQUAL "thread")
  set(_qdslam_e2e_timeout 1800)
endif()
# One label: gtest_discover_tests splits a list value ("server;dds;e2e" set LABELS server only).
gtest_discover_tests(qdslam_server_e2e_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${_qdslam_e2e_timeout}
  LABELS e2e)
