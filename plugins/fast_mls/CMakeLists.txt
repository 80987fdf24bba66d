# "fast_mls": plane-fit MLS denoiser on the shared kNN graph (no PCL).
qdslam_plugin(fast_mls SOURCES fast_mls.cpp LIBS TBB::tbb)
