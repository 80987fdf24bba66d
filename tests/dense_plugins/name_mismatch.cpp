// A well-formed plugin whose declared name differs from its file name.
#include "core/dense/plugin_params.hpp"

namespace {
std::unique_ptr<qdslam::Denoiser> create(const qdslam::DenoiserSettings&, const qdslam::PluginParams&) {
  return nullptr;
}
qdslam::PluginDescriptor make() {
  qdslam::PluginDescriptor d;
  d.api_version = qdslam::kPluginApiVersion;
  d.name = "somebody_else";
  d.kind = qdslam::PluginKind::kDenoiser;
  d.version = "1.0.0";
  d.description = "declares a name its file does not carry";
  d.create_denoiser = &create;
  return d;
}
const qdslam::PluginDescriptor kDescriptor = make();
}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
