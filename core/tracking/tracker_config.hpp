// The config sections the tracker reads: its own, and the two its FrameBuilder needs to turn an
// image into features. The tracker takes these by value rather than the whole SystemConfig, so
// tracking does not depend on core/pipeline (dependencies point one way, see core/module_order.txt).
#pragma once

#include "core/features/feature_config.hpp"
#include "core/image/preprocess_config.hpp"
#include "core/tracking/tracking_config.hpp"

namespace qdslam {

struct TrackerConfig {
  PreprocessConfig preprocess;
  FeatureConfig features;
  TrackingConfig tracking;
};

}  // namespace qdslam
