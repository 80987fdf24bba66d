# End-to-end tests: the programs as a user runs them, and the SLAM stages on real and synthetic data.
add_executable(qdslam_integration_tests atlas_test.cpp cli_test.cpp loop_test.cpp quality_test.cpp slam_test.cpp)
target_link_libraries(qdslam_integration_tests PRIVATE qdslam::options qdslam::pipeline qdslam::io qdslam::eval
  qdslam_synth nlohmann_json::nlohmann_json GTest::gtest_main)
target_include_directories(qdslam_integration_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(qdslam_integration_tests PRIVATE
  QDSLAM_DATA_DIR="${QDSLAM_DATA_DIR}"
  QDSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  QDSLAM_SYNTH_EXE="$<TARGET_FILE:qdslam-synth>"
  QDSLAM_EVAL_EXE="$<TARGET_FILE:qdslam-eval>"
  QDSLAM_DEPTH2CLOUD_EXE="$<TARGET_FILE:qdslam-depth2cloud>"
  QDSLAM_CONFIG_EXE="$<TARGET_FILE:qdslam-config>"
  QDSLAM_RUN_EXE="$<TARGET_FILE:qdslam-run>")
add_dependencies(qdslam_integration_tests qdslam-synth qdslam-eval qdslam-depth2cloud qdslam-config qdslam-run)
gtest_discover_tests(qdslam_integration_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 LABELS integration)
