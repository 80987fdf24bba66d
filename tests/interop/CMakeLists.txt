# Cross-vendor test: a Fast DDS SlamPublisher (this process) -> the CycloneDDS subscriber
# (qdslam-cyclone-sub, another process), inside a private network namespace.
add_executable(qdslam_interop_tests cyclone_interop_test.cpp)
target_link_libraries(qdslam_interop_tests PRIVATE qdslam::options qdslam::transport GTest::gtest_main)
target_include_directories(qdslam_interop_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(qdslam_interop_tests PRIVATE
  QDSLAM_CYCLONE_SUB="$<TARGET_FILE:qdslam-cyclone-sub>")
add_dependencies(qdslam_interop_tests qdslam-cyclone-sub)
set_target_properties(qdslam_interop_tests PROPERTIES CROSSCOMPILING_EMULATOR ${QDSLAM_NETNS_LAUNCHER})
gtest_discover_tests(qdslam_interop_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 LABELS interop)
