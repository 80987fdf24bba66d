# qdslam — monocular quasi-dense SLAM server for laparoscopic surgery.
cmake_minimum_required(VERSION 3.22)
# C is declared because PCL's CMake config (plugins) probes MPI::MPI_C through VTK.
project(qdslam VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "Real-time monocular quasi-dense SLAM for laparoscopy")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(QDSLAM_BUILD_TESTS "Build the unit and integration tests" ON)
option(QDSLAM_BUILD_TOOLS "Build qdslam-synth, qdslam-eval and the other tools" ON)
option(QDSLAM_BUILD_PLUGINS "Build the matcher / outlier-filter / denoiser plugins (needs PCL)" ON)
option(QDSLAM_BUILD_SERVER "Build transport (Fast DDS), qdslam-server and the clients" ON)
set(QDSLAM_SANITIZE "" CACHE STRING "Sanitizers: '', 'address' (ASan+UBSan) or 'thread' (TSan)")
set(QDSLAM_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "Real data sets used by the tests (kitti06, sinus, hamlyn)")

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(GNUInstallDirs)
include(QdslamCompilerOptions)
include(QdslamDependencies)

add_subdirectory(core)
if(QDSLAM_BUILD_PLUGINS)
  add_subdirectory(plugins)
endif()
if(QDSLAM_BUILD_SERVER)
  add_subdirectory(transport)
  add_subdirectory(server)
  add_subdirectory(clients)
endif()
if(QDSLAM_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(QDSLAM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(QdslamInstall)
