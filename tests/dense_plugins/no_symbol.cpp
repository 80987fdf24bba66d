// A shared library named like a plugin that exports no entry point.
#include "core/dense/plugin_params.hpp"

QDSLAM_PLUGIN_EXPORT int qdslam_not_the_entry_point() { return 42; }
