# "fast_sor": statistical outlier removal from the shared kNN graph (no PCL).
qdslam_plugin(fast_sor SOURCES fast_sor.cpp LIBS TBB::tbb)
