// A plugin that needs a symbol no library provides, so dlopen(RTLD_NOW) fails.
#include "core/dense/plugin_params.hpp"

extern "C" int qdslam_symbol_that_does_not_exist();

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() {
  return qdslam_symbol_that_does_not_exist() ? nullptr : nullptr;
}
