# The "ncc" matcher: a static PIC library (also linked directly by the densifier tests) and the
# plugin module the registry loads.
add_library(qdslam_ncc_matcher STATIC ncc_matcher.cpp)
target_include_directories(qdslam_ncc_matcher PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(qdslam_ncc_matcher PUBLIC qdslam::dense PRIVATE qdslam::options)
set_target_properties(qdslam_ncc_matcher PROPERTIES POSITION_INDEPENDENT_CODE ON)
qdslam_plugin(ncc SOURCES plugin.cpp LIBS qdslam_ncc_matcher)
