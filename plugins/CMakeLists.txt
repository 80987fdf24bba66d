# One shared library per plugin (MODULE libraries, dlopen()ed by core/dense's registry).
# PCL is used here and nowhere in core. Built plugins land in ${PROJECT_BINARY_DIR}/plugins so
# that tests and uninstalled tools find them; installed to <libdir>/qdslam/plugins.
set(QDSLAM_PLUGIN_OUTPUT_DIR "${PROJECT_BINARY_DIR}/plugins")

# qdslam_plugin(NAME SOURCES ... LIBS ...) -> libqdslam_plugin_NAME.so
function(qdslam_plugin name)
  cmake_parse_arguments(P "" "" "SOURCES;LIBS" ${ARGN})
  add_library(qdslam_plugin_${name} MODULE ${P_SOURCES})
  target_link_libraries(qdslam_plugin_${name} PRIVATE qdslam::options qdslam::dense ${P_LIBS})
  set_target_properties(qdslam_plugin_${name} PROPERTIES
    LIBRARY_OUTPUT_DIRECTORY "${QDSLAM_PLUGIN_OUTPUT_DIR}"
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  install(TARGETS qdslam_plugin_${name} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/qdslam/plugins)
  set_property(GLOBAL APPEND PROPERTY QDSLAM_PLUGIN_TARGETS qdslam_plugin_${name})
endfunction()
