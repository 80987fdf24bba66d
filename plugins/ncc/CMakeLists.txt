# The "ncc" matcher: a static PIC library (also linked directly by the densifier tests) and the
# plugin module the registry loads.
add_library(qdslam_ncc_matcher STATIC ncc_matcher.cpp)
# The AVX2 kernels are a file of their own, the only one built with -mavx2 (the matcher picks
# them at run time); the build itself stays at the baseline instruction set.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64)$" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_sources(qdslam_ncc_matcher PRIVATE ncc_kernels_avx2.cpp)
  set_source_files_properties(ncc_kernels_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2")
endif()
target_include_directories(qdslam_ncc_matcher PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(qdslam_ncc_matcher PUBLIC qdslam::dense PRIVATE qdslam::options)
set_target_properties(qdslam_ncc_matcher PROPERTIES POSITION_INDEPENDENT_CODE ON)
qdslam_plugin(ncc SOURCES plugin.cpp LIBS qdslam_ncc_matcher)
