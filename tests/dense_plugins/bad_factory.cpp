// A plugin that says it is a denoiser but only provides a matcher factory.
#include "core/dense/plugin_params.hpp"

namespace {
std::unique_ptr<qdslam::Matcher> create(const qdslam::MatcherSettings&, const qdslam::PluginParams&) {
  return nullptr;
}
qdslam::PluginDescriptor make() {
  qdslam::PluginDescriptor d;
  d.api_version = qdslam::kPluginApiVersion;
  d.name = "bad_factory";
  d.kind = qdslam::PluginKind::kDenoiser;
  d.version = "1.0.0";
  d.description = "kind and factory disagree";
  d.create_matcher = &create;
  return d;
}
const qdslam::PluginDescriptor kDescriptor = make();
}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
