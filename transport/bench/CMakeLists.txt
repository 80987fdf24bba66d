# qdslam-bench-dds: pose latency and large-cloud delivery across processes (see bench_dds.cpp).
qdslam_program(qdslam-bench-dds SOURCES bench_dds.cpp
  LIBS qdslam::transport CLI11::CLI11 nlohmann_json::nlohmann_json)
if(TARGET qdslam-cyclone-sub)
  target_compile_definitions(qdslam-bench-dds PRIVATE QDSLAM_CYCLONE_SUB="$<TARGET_FILE:qdslam-cyclone-sub>")
  add_dependencies(qdslam-bench-dds qdslam-cyclone-sub)
endif()
