# One shared library per plugin (MODULE libraries, dlopen()ed by core/dense's registry).
# PCL is used here and nowhere in core. Built plugins land in ${PROJECT_BINARY_DIR}/plugins so
# that tests and uninstalled tools find them; installed to <libdir>/qdslam/plugins.
set(QDSLAM_PLUGIN_OUTPUT_DIR "${PROJECT_BINARY_DIR}/plugins")

# qdslam_plugin(NAME SOURCES ... LIBS ...) -> libqdslam_plugin_NAME.so
function(qdslam_plugin name)
  cmake_parse_arguments(P "UNINSTRUMENTED" "" "SOURCES;LIBS" ${ARGN})
  add_library(qdslam_plugin_${name} MODULE ${P_SOURCES})
  target_link_libraries(qdslam_plugin_${name} PRIVATE qdslam::options qdslam::dense ${P_LIBS})
  if(P_UNINSTRUMENTED AND QDSLAM_SANITIZE STREQUAL "address")
    # A thin wrapper of uninstrumented PCL, which allocates Eigen-aligned memory the wrapper frees
    # (pcl::PointCloud's inline destructor). Under ASan Eigen's inline allocator switches to its own
    # aligned scheme (it does not rely on ASan's malloc alignment) and cannot free what PCL's
    # library allocated with plain malloc: the wrapper is compiled without the sanitizers.
    # (On the sources: their options come after the target's, whose -fsanitize would win.)
    set_source_files_properties(${P_SOURCES} PROPERTIES COMPILE_OPTIONS -fno-sanitize=all)
  endif()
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
