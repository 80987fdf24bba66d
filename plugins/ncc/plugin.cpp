// The "ncc" matcher plugin: the registry's entry point around NccMatcher (ncc_matcher.hpp).
#include <string>

#include "core/dense/plugin_api.hpp"
#include "core/dense/plugin_params.hpp"
#include "plugins/ncc/ncc_matcher.hpp"

namespace {

constexpr const char* kPluginName = "ncc";

std::vector<qdslam::PluginParameter> ncc_parameters() {
  return {
      {"max_invalid_fraction", "0.25",
       "share of invalid (masked: specular, outside the view) pixels a window may cover and still be scored over the "
       "pixels valid in both windows, [0, 1]; the centre must be valid"},
      {"min_std", "0", "windows with an intensity standard deviation below this (grey levels) score -1, [0, 255]"},
  };
}

std::unique_ptr<qdslam::Matcher> create_ncc(const qdslam::MatcherSettings& settings,
                                            const qdslam::PluginParams& params) {
  qdslam::check_param_keys(kPluginName, params, ncc_parameters());
  qdslam::NccOptions o;
  o.window = settings.window;
  o.max_invalid_fraction = qdslam::param_double(params, "max_invalid_fraction", o.max_invalid_fraction, 0.0, 1.0);
  o.min_std = qdslam::param_double(params, "min_std", o.min_std, 0.0, 255.0);
  return std::make_unique<qdslam::NccMatcher>(o);
}

const qdslam::PluginDescriptor kDescriptor = [] {
  qdslam::PluginDescriptor d;
  d.api_version = qdslam::kPluginApiVersion;
  d.name = kPluginName;
  d.kind = qdslam::PluginKind::kMatcher;
  d.version = "1.0.0";
  d.description = "zero-mean normalised cross-correlation of N x N windows (the paper's matcher), score in [-1, 1]";
  d.parameters = &ncc_parameters;
  d.create_matcher = &create_ncc;
  return d;
}();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
