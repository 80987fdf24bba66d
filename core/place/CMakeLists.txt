# Place recognition: bag-of-binary-words vocabulary over ORB descriptors and the keyframe
# inverted index. Sources are globbed so that new files join the module without editing this list.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
qdslam_module(place
  SOURCES ${_sources}
  PUBLIC_DEPS qdslam::features qdslam::base opencv_core)
# Where a vocabulary setting "shipped" is looked for: the installed copy, then the source tree's.
target_compile_definitions(qdslam_place PRIVATE
  QDSLAM_VOCABULARY_INSTALLED="${CMAKE_INSTALL_FULL_DATADIR}/qdslam/config/orb_vocabulary.qdvoc"
  QDSLAM_VOCABULARY_SOURCE="${PROJECT_SOURCE_DIR}/config/orb_vocabulary.qdvoc")
