# "mls": PCL's MovingLeastSquares (the paper's implementation).
qdslam_plugin(mls UNINSTRUMENTED SOURCES mls.cpp LIBS pcl_common pcl_kdtree pcl_search pcl_surface)
