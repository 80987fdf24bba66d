# Command-line programs: generator, evaluators, runner, benchmark and the other researcher tools.
foreach(_t synth eval depth2cloud config run bench densify bench_dense dense_diag plugins postprocess vocab)
  add_subdirectory(${_t})
endforeach()
