# Deliberately broken (and one deliberately faulty) plugin libraries for the registry and
# post-processing tests. They land in this build directory, never in the real plugin directory,
# and are not installed; the tests point a PluginRegistry at this directory.
set(_dir "${CMAKE_CURRENT_BINARY_DIR}")
set(_broken wrong_version no_symbol null_descriptor name_mismatch bad_factory unresolved faulty faulty_filter)
foreach(_p ${_broken})
  add_library(qdslam_test_plugin_${_p} MODULE ${_p}.cpp)
  target_link_libraries(qdslam_test_plugin_${_p} PRIVATE qdslam::options qdslam::dense)
  set_target_properties(qdslam_test_plugin_${_p} PROPERTIES
    OUTPUT_NAME qdslam_plugin_${_p} LIBRARY_OUTPUT_DIRECTORY "${_dir}"
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  list(APPEND _targets qdslam_test_plugin_${_p})
endforeach()
# Not a shared library at all, only named like one.
file(WRITE "${_dir}/libqdslam_plugin_garbage.so" "this is not an ELF file\n")
add_custom_target(qdslam_test_plugins DEPENDS ${_targets})
