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
add_subdirectory(ncc)

# PCL for the sor and mls plugins, found once. VTK is not wanted (it needs MPI's C target and drags
# Qt/VTK include paths into every pcl_surface user).
set(CMAKE_DISABLE_FIND_PACKAGE_VTK ON)
find_package(PCL 1.12 REQUIRED COMPONENTS common kdtree search filters surface)
add_subdirectory(sor)
add_subdirectory(mls)
add_subdirectory(fast_sor)
add_subdirectory(fast_mls)
add_subdirectory(zncc_grad)
