# One GoogleTest executable per module: tests/<module>/*_test.cpp -> qdslam_<module>_tests.
include(GoogleTest)
# ThreadSanitizer runs the tests 10-50x slower (scripts/tsan): the per-test bound grows with it.
set(QDSLAM_TEST_TIMEOUT 120)
if(QDSLAM_SANITIZE STREQUAL "thread")
  set(QDSLAM_TEST_TIMEOUT 1200)
endif()
# Node.js runs the MCAP validator (tests/mcap) and the headless-browser check (tests/viewer).
find_program(QDSLAM_NODE node)

function(qdslam_test module)
  cmake_parse_arguments(T "" "" "LIBS" ${ARGN})
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*_test.cpp)
  if(NOT _srcs)
    message(FATAL_ERROR "tests/${module} has no *_test.cpp")
  endif()
  add_executable(qdslam_${module}_tests ${_srcs})
  target_link_libraries(qdslam_${module}_tests PRIVATE qdslam::options ${T_LIBS} GTest::gtest_main GTest::gmock)
  target_include_directories(qdslam_${module}_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(qdslam_${module}_tests PRIVATE
    QDSLAM_DATA_DIR="${QDSLAM_DATA_DIR}"
    QDSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    QDSLAM_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(qdslam_${module}_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${QDSLAM_TEST_TIMEOUT} LABELS ${module})
endfunction()

qdslam_test(base LIBS qdslam::base TBB::tbb)
qdslam_test(geometry LIBS qdslam::geometry opencv_calib3d)
qdslam_test(image LIBS qdslam::image opencv_imgcodecs)
qdslam_test(features LIBS qdslam::features)
qdslam_test(place LIBS qdslam::place)
qdslam_test(map LIBS qdslam::map)
qdslam_test(tracking LIBS qdslam::tracking)
qdslam_test(mapping LIBS qdslam::mapping)
qdslam_test(loop LIBS qdslam::loop)
qdslam_test(io LIBS qdslam::io nlohmann_json::nlohmann_json ${QDSLAM_DEFLATE_LIBRARY})
qdslam_test(eval LIBS qdslam::eval qdslam::io)
qdslam_test(pipeline LIBS qdslam::pipeline)
qdslam_test(dense LIBS qdslam::dense qdslam_ncc_matcher qdslam::io qdslam::image)
# The registry and post-processing tests load the real plugins and the deliberately broken ones.
add_subdirectory(dense_plugins)
get_property(_qdslam_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
add_dependencies(qdslam_dense_tests qdslam_test_plugins ${_qdslam_plugins})
if(QDSLAM_BUILD_TOOLS)
  qdslam_test(synth LIBS qdslam_synth qdslam::io qdslam::eval)
  add_subdirectory(integration)
endif()

if(QDSLAM_BUILD_SERVER)
  add_subdirectory(transport)
  if(QDSLAM_HAVE_CYCLONEDDS)
    add_subdirectory(interop)
  endif()
endif()

# qdslam-server: unit tests without a network (recording sink, device doubles), and the end-to-end
# test (server process + DDS subscriber in a private network namespace) in server_e2e/.
if(QDSLAM_BUILD_SERVER AND QDSLAM_BUILD_TOOLS)
  qdslam_test(server LIBS qdslam::server_core qdslam::transport qdslam_synth)
  get_property(_qdslam_server_plugins GLOBAL PROPERTY QDSLAM_PLUGIN_TARGETS)
  add_dependencies(qdslam_server_tests ${_qdslam_server_plugins})
  add_subdirectory(server_e2e)
  # The OpenIGTLink endpoint, read by a client on the OpenIGTLink library: TCP on loopback, inside a
  # private network namespace like the DDS tests (run_in_netns.sh as the launcher).
  file(GLOB _igtl_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/igtl/*_test.cpp)
  add_executable(qdslam_igtl_tests ${_igtl_srcs})
  target_link_libraries(qdslam_igtl_tests PRIVATE qdslam::options qdslam::server_core qdslam_openigtlink qdslam_synth
    GTest::gtest_main)
  target_include_directories(qdslam_igtl_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(qdslam_igtl_tests PRIVATE
    QDSLAM_DATA_DIR="${QDSLAM_DATA_DIR}" QDSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}" QDSLAM_BINARY_DIR="${PROJECT_BINARY_DIR}")
  add_dependencies(qdslam_igtl_tests ${_qdslam_server_plugins})
  set_target_properties(qdslam_igtl_tests PROPERTIES CROSSCOMPILING_EMULATOR ${QDSLAM_NETNS_LAUNCHER})
  gtest_discover_tests(qdslam_igtl_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${QDSLAM_TEST_TIMEOUT} LABELS server)
  # The browser view's server, read by a Beast WebSocket client of the test's own (loopback TCP, in a
  # private network namespace too). The headless-browser check is in server_e2e (tests/viewer/*.mjs).
  add_executable(qdslam_viewer_tests viewer/viewer_server_test.cpp)
  target_link_libraries(qdslam_viewer_tests PRIVATE qdslam::options qdslam_viewer Boost::headers
    nlohmann_json::nlohmann_json opencv_imgcodecs GTest::gtest_main)
  target_include_directories(qdslam_viewer_tests PRIVATE ${PROJECT_SOURCE_DIR})
  set_target_properties(qdslam_viewer_tests PROPERTIES CROSSCOMPILING_EMULATOR ${QDSLAM_NETNS_LAUNCHER})
  gtest_discover_tests(qdslam_viewer_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${QDSLAM_TEST_TIMEOUT} LABELS server)
endif()

# ThreadSanitizer builds: proof that the run uses the TSan-instrumented libtbb (see the file).
if(QDSLAM_SANITIZE STREQUAL "thread")
  add_executable(qdslam_tbb_handoff_check sanitizers/tbb_handoff_check.cpp)
  target_link_libraries(qdslam_tbb_handoff_check PRIVATE qdslam::options TBB::tbb)
  add_test(NAME tbb_handoff_check COMMAND qdslam_tbb_handoff_check)
  set_tests_properties(tbb_handoff_check PROPERTIES TIMEOUT 120 LABELS sanitizers)
endif()

# Includes point one way (scripts/check-includes; the core order is core/module_order.txt):
# include_order checks the repository; include_order_fixture shows that the check fails on a small
# tree holding the tracker's old upward include (and one example of each other rule).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME include_order COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-includes
         --root ${PROJECT_SOURCE_DIR})
add_test(NAME include_order_fixture
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/include_check/fixture_test.py
                 ${PROJECT_SOURCE_DIR}/scripts/check-includes ${PROJECT_SOURCE_DIR}/core/module_order.txt)
set_tests_properties(include_order include_order_fixture PROPERTIES TIMEOUT 60 LABELS include_check)
# class_rules: no class over ~300 lines of members and logic without a reason above it, no two
# classes with the same name (scripts/check-classes); class_rules_fixture shows it fails on both.
# The MCAP validator itself (tests/mcap): it accepts good files and rejects corrupted ones.
if(QDSLAM_NODE)
  add_test(NAME mcap_validator_selftest COMMAND ${QDSLAM_NODE} ${PROJECT_SOURCE_DIR}/tests/mcap/selftest.mjs)
  set_tests_properties(mcap_validator_selftest PROPERTIES TIMEOUT 120 LABELS io)
endif()
add_test(NAME class_rules COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-classes ${PROJECT_SOURCE_DIR})
add_test(NAME class_rules_fixture
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/include_check/class_rules_fixture.py
                 ${PROJECT_SOURCE_DIR}/scripts/check-classes)
set_tests_properties(class_rules class_rules_fixture PROPERTIES TIMEOUT 60 LABELS include_check)

# docs/architecture.dot stays true: it names every core module and plugin, and the committed SVG
# is its rendering (skipped where Graphviz is missing; scripts/install-deps installs it).
add_test(NAME architecture_names
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/architecture/architecture_test.py names ${PROJECT_SOURCE_DIR})
add_test(NAME architecture_render
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/architecture/architecture_test.py render ${PROJECT_SOURCE_DIR})
set_tests_properties(architecture_names architecture_render PROPERTIES TIMEOUT 60 LABELS docs)
set_tests_properties(architecture_render PROPERTIES SKIP_RETURN_CODE 77)

# qdslam-bench-server on 20 KITTI frames: it finishes, writes every figure, samples the memory.
if(TARGET qdslam-bench-server)
  add_test(NAME bench_server_smoke
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/server/bench_server_check.py
                   $<TARGET_FILE:qdslam-bench-server> ${QDSLAM_DATA_DIR}/kitti06_frames0-50
                   ${CMAKE_CURRENT_BINARY_DIR}/bench_server_smoke)
  set_tests_properties(bench_server_smoke PROPERTIES TIMEOUT 300 LABELS "server;scripts")
endif()

# scripts/compare-builds (old and new qdslam-run back to back, new / old ratios): the same program
# twice on a few KITTI frames gives ratio 1 for the deterministic figures; a missing program is
# named in a clear error.
if(QDSLAM_BUILD_TOOLS)
  add_test(NAME compare_builds
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/compare-builds
                   --old $<TARGET_FILE:qdslam-run> --new $<TARGET_FILE:qdslam-run> --repeat 1
                   -- --dataset ${QDSLAM_DATA_DIR}/kitti06_frames0-50 --no-dense --max-frames 15 --no-backfill)
  set_tests_properties(compare_builds PROPERTIES TIMEOUT 120 LABELS scripts
                       PASS_REGULAR_EXPRESSION "frames tracked +[0-9]+ +[0-9]+ +1\\.000")
  add_test(NAME compare_builds_bad_program
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/compare-builds
                   --old ${CMAKE_CURRENT_BINARY_DIR}/no-such-qdslam-run --new $<TARGET_FILE:qdslam-run>
                   -- --dataset ${QDSLAM_DATA_DIR}/kitti06_frames0-50)
  set_tests_properties(compare_builds_bad_program PROPERTIES TIMEOUT 60 LABELS scripts
                       PASS_REGULAR_EXPRESSION "--old .*no-such-qdslam-run: not an executable file")
endif()
