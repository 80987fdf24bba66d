// The whole configuration of a qdslam run: one section per module, parsed and validated
// in one place (here), printed at start-up. Sections are added as modules land.
#pragma once

#include <string>

#include "core/base/config.hpp"
#include "core/dense/dense_config.hpp"
#include "core/features/feature_config.hpp"
#include "core/image/preprocess_config.hpp"
#include "core/loop/loop_config.hpp"
#include "core/mapping/mapping_config.hpp"
#include "core/tracking/tracker_config.hpp"
#include "core/tracking/tracking_config.hpp"

namespace qdslam {

struct SystemConfig {
  std::string log_level = "info";
  PreprocessConfig preprocess;
  FeatureConfig features;
  TrackingConfig tracking;
  MappingConfig mapping;
  LoopConfig loop;
  DensifyConfig densify;
  PostprocessConfig postprocess;

  template <class V>
  void visit(V& v) {
    v("log_level", log_level, "stderr log level", OneOf{"trace", "debug", "info", "warn", "error", "off"});
    v.section("preprocess", preprocess);
    v.section("features", features);
    v.section("tracking", tracking);
    v.section("mapping", mapping);
    v.section("loop", loop);
    v.section("densify", densify);
    v.section("postprocess", postprocess);
  }
};

// The sections the tracking stage reads.
inline TrackerConfig tracker_config(const SystemConfig& c) {
  return {c.preprocess, c.features, c.tracking, c.densify.enabled};
}

// Reads a config file; absent keys keep their defaults. Throws ConfigError naming file, key, value, range.
SystemConfig load_system_config(const std::string& path);
// Parses config text (for tests and for configs received over the command topic).
SystemConfig parse_system_config(const std::string& yaml_text, const std::string& source = "<text>");
// The effective configuration as commented YAML, loadable again.
std::string print_system_config(const SystemConfig& cfg);

}  // namespace qdslam
