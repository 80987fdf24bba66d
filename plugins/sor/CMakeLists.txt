# "sor": PCL's StatisticalOutlierRemoval (the paper's implementation).
qdslam_plugin(sor UNINSTRUMENTED SOURCES sor.cpp LIBS pcl_common pcl_kdtree pcl_search pcl_filters)
