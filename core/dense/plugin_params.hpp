// Helpers for plugin authors: typed reading of a plugin's own parameters (the config's
// `*_params` maps) with ranges, and the export macro of the entry point. A bad value is a
// ConfigError naming the key, the value and what is allowed; the registry adds the plugin's name.
#pragma once

#include <string>
#include <vector>

#include "core/dense/plugin_api.hpp"

// The entry point must stay visible although plugins are built with hidden visibility:
//   QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { ... }
#define QDSLAM_PLUGIN_EXPORT extern "C" __attribute__((visibility("default")))

namespace qdslam {

// `def` when the key is absent; otherwise the value, which must parse completely and lie in [lo, hi].
double param_double(const PluginParams& params, const std::string& key, double def, double lo, double hi);
int param_int(const PluginParams& params, const std::string& key, int def, int lo, int hi);
// true/false, yes/no, on/off, 1/0.
bool param_bool(const PluginParams& params, const std::string& key, bool def);
// One of `allowed`.
std::string param_choice(const PluginParams& params, const std::string& key, const std::string& def,
                         const std::vector<std::string>& allowed);

// Throws ConfigError for the first key of `params` that is not in `accepted`, naming the plugin,
// the key and the accepted keys.
void check_param_keys(const std::string& plugin, const PluginParams& params,
                      const std::vector<PluginParameter>& accepted);

}  // namespace qdslam
