# Command-line programs: generator, evaluator and the other researcher tools.
foreach(_t synth eval depth2cloud config run bench)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_t}/CMakeLists.txt)  # TEMP-GUARD
    add_subdirectory(${_t})
  endif()
endforeach()
