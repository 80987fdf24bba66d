// A plugin from another API version whose descriptor is laid out differently: only the version
// field exists, so a registry that read anything before checking it would read past the object.
#include "core/dense/plugin_params.hpp"

namespace {
struct FutureDescriptor {
  int api_version = qdslam::kPluginApiVersion + 7;
};
const FutureDescriptor kDescriptor;
}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() {
  return reinterpret_cast<const qdslam::PluginDescriptor*>(&kDescriptor);
}
