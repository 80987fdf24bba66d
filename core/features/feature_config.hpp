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
  // Frames wider than this are detected on a pyramid whose finest level is the frame downscaled to
  // this width (0 = always full resolution). HD endoscopy holds little texture at the pixel scale:
  // corners found there are sensor and compression noise that does not repeat between frames, and
  // the averaging also keeps the equalisation below from amplifying that noise.
  int max_detection_width = 960;
  // Contrast-limited adaptive histogram equalisation of a downscaled finest level before detection
  // (the clip limit; 0 = off): dark, smooth mucosa holds texture of a few grey levels, below FAST's
  // thresholds until it is stretched. Frames detected at full resolution are equalised only under
  // clahe_max_contrast.
  // Descriptors are computed on the equalised levels too; the densifier still sees the
  // unequalised image. docs/slam.md has the measurements behind both.
  double clahe_clip = 2.0;
  // Frames detected at full resolution are equalised too when their relative contrast in view
  // (standard deviation / mean of the grey levels) is below this (0 = never): smoke or haze is a
  // bright veil that flattens a whole frame — then the stretched texture is worth its amplified
  // noise. A veil lowers this ratio well below a dark or low-texture scene's.
  double clahe_max_contrast = 0.15;
  // Detect and describe the pyramid's levels in parallel (TBB tasks; the same features either way):
  // a frame's features come sooner when a core is free, for the same CPU time.
  bool parallel_levels = true;

  template <class V>
  void visit(V& v) {
    v("num_features", num_features, "ORB features per frame", in_range(50, 20000));
    v("pyramid_levels", pyramid_levels, "levels of the scale pyramid", in_range(1, 16));
    v("scale_factor", scale_factor, "scale between pyramid levels", in_range(1.01, 2.0));
    v("fast_threshold", fast_threshold, "initial FAST threshold", in_range(1, 255));
    v("fast_min_threshold", fast_min_threshold, "FAST threshold for low-contrast cells", in_range(1, 255));
    v("grid_cell_px", grid_cell_px, "cell size used to spread keypoints (px)", in_range(8, 256));
    v("max_detection_width", max_detection_width,
      "wider frames are detected on a pyramid whose finest level is downscaled to this width (px; 0 = full "
      "resolution)",
      in_range(0, 100000));
    v("clahe_clip", clahe_clip,
      "contrast-limited histogram equalisation of a downscaled detection image (frames wider than "
      "max_detection_width): its clip limit (0 = off)",
      in_range(0.0, 40.0));
    v("clahe_max_contrast", clahe_max_contrast,
      "frames detected at full resolution are equalised too when their relative contrast in view (standard "
      "deviation / mean grey level: smoke, haze) is below this (0 = never)",
      in_range(0.0, 10.0));
    v("parallel_levels", parallel_levels,
      "detect and describe the pyramid's levels in parallel (the same features; sooner when a core is free)");
  }
  void check() const {
    if (max_detection_width != 0 && max_detection_width < 64)
      throw ConfigError("config key 'max_detection_width' (" + std::to_string(max_detection_width) +
                        ") must be 0 (full resolution) or at least 64 px");
    if (fast_min_threshold > fast_threshold)
      throw ConfigError("config key 'fast_min_threshold' (" + std::to_string(fast_min_threshold) +
                        ") must not exceed 'fast_threshold' (" + std::to_string(fast_threshold) + ")");
  }
};

}  // namespace qdslam
