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
  // Whether frames keep their grey, mask and colour images (FrameData::gray, valid_mask, color).
  // Only densification reads them after feature extraction, and at 1280x720 they are 4.6 MB a
  // keyframe, most of the memory of a run without it.
  bool keep_images = true;
};

}  // namespace qdslam
