// A plugin whose entry point returns no descriptor.
#include "core/dense/plugin_params.hpp"

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return nullptr; }
