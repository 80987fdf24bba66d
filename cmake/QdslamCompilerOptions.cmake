# Warnings, sanitizers and ccache, applied to every qdslam target through qdslam_options.
find_program(QDSLAM_CCACHE ccache)
if(QDSLAM_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_C_COMPILER_LAUNCHER "${QDSLAM_CCACHE}")
  set(CMAKE_CXX_COMPILER_LAUNCHER "${QDSLAM_CCACHE}")
endif()

add_library(qdslam_options INTERFACE)
add_library(qdslam::options ALIAS qdslam_options)
target_compile_options(qdslam_options INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast -Wcast-align
  -Woverloaded-virtual -Wimplicit-fallthrough)

if(QDSLAM_SANITIZE STREQUAL "address")
  set(_san -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
elseif(QDSLAM_SANITIZE STREQUAL "thread")
  set(_san -fsanitize=thread -fno-omit-frame-pointer)
elseif(NOT QDSLAM_SANITIZE STREQUAL "")
  message(FATAL_ERROR "QDSLAM_SANITIZE='${QDSLAM_SANITIZE}': allowed values are '', 'address', 'thread'")
endif()
if(_san)
  target_compile_options(qdslam_options INTERFACE ${_san})
  target_link_options(qdslam_options INTERFACE ${_san})
endif()

# qdslam_module(NAME SOURCES...) — one static library per core module, exported as qdslam::NAME.
function(qdslam_module name)
  cmake_parse_arguments(M "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  if(NOT M_SOURCES)
    message(FATAL_ERROR "qdslam module ${name} has no sources")
  endif()
  add_library(qdslam_${name} STATIC ${M_SOURCES})
  add_library(qdslam::${name} ALIAS qdslam_${name})
  set_target_properties(qdslam_${name} PROPERTIES EXPORT_NAME ${name} OUTPUT_NAME qdslam_${name})
  target_include_directories(qdslam_${name} PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/qdslam>)
  target_link_libraries(qdslam_${name} PUBLIC ${M_PUBLIC_DEPS} PRIVATE qdslam::options ${M_PRIVATE_DEPS})
  set_property(GLOBAL APPEND PROPERTY QDSLAM_EXPORTED_TARGETS qdslam_${name})
endfunction()

# qdslam_program(NAME SOURCES... LIBS ...) — an installed command-line program.
function(qdslam_program name)
  cmake_parse_arguments(P "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${P_SOURCES})
  target_link_libraries(${name} PRIVATE qdslam::options ${P_LIBS})
  install(TARGETS ${name} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endfunction()
