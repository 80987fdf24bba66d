// ORB feature extraction parameters (ORB-SLAM defaults, which the paper uses).
#pragma once

#include "core/base/config.hpp"

namespace qdslam {

struct FeatureConfig {
  int num_features = 2000;       // per frame, spread over the image
  int pyramid_levels = 8;        // scale pyramid levels
  double scale_factor = 1.2;     // between pyramid levels
  int fast_threshold = 20;       // initial FAST threshold
  int fast_min_threshold = 7;    // fallback FAST threshold in low-contrast cells
  int grid_cell_px = 32;         // cell size of the spreading grid

  template <class V>
  void visit(V& v) {
    v("num_features", num_features, "ORB features per frame", in_range(50, 20000));
    v("pyramid_levels", pyramid_levels, "levels of the scale pyramid", in_range(1, 16));
    v("scale_factor", scale_factor, "scale between pyramid levels", in_range(1.01, 2.0));
    v("fast_threshold", fast_threshold, "initial FAST threshold", in_range(1, 255));
    v("fast_min_threshold", fast_min_threshold, "FAST threshold for low-contrast cells", in_range(1, 255));
    v("grid_cell_px", grid_cell_px, "cell size used to spread keypoints (px)", in_range(8, 256));
  }
  void check() const {
    if (fast_min_threshold > fast_threshold)
      throw ConfigError("config key 'fast_min_threshold' (" + std::to_string(fast_min_threshold) +
                        ") must not exceed 'fast_threshold' (" + std::to_string(fast_threshold) + ")");
  }
};

}  // namespace qdslam
