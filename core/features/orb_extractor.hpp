// ORB features spread evenly over the image: an 8-level x1.2 scale pyramid (its finest level
// downscaled for frames wider than FeatureConfig::max_detection_width), FAST (our own, vectorised: fast.hpp) with an
// adaptive threshold per grid cell, a quadtree that keeps the strongest corner per region, and
// intensity-centroid orientation. OpenCV computes the rBRIEF descriptors for our keypoints. The
// levels are detected and described in parallel (TBB tasks).
// Keypoints never lie in masked pixels (specular highlights, outside the endoscope's view).
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <vector>

#include "core/features/feature_config.hpp"

namespace qdslam {

struct FrameFeatures {
  std::vector<cv::KeyPoint> keypoints;  // image pixel coordinates; octave = pyramid level; angle in degrees
  cv::Mat descriptors;                  // keypoints.size() x 32, CV_8U
  std::vector<double> level_scales;     // image pixels per pixel of each level: detection_scale x scale_factor^level
};

// CPU time of the steps of one extract() (ms), summed over the pyramid's levels and the threads
// that ran them.
struct OrbStepTimes {
  double pyramid_ms = 0;      // resizing each level from the previous one
  double equalise_ms = 0;     // the contrast test and CLAHE of the finest level
  double fast_ms = 0;         // FAST corners with non-maximum suppression
  double spread_ms = 0;       // grid cells, adaptive threshold and quadtree
  double orientation_ms = 0;  // intensity centroid angles
  double descriptor_ms = 0;   // rBRIEF (smoothing the level and sampling the pattern)
  // Of the steps above, the CPU time spent on other threads than the caller's (the levels run in
  // parallel, FeatureConfig::parallel_levels): what the caller's thread CPU clock does not see.
  double other_threads_ms = 0;
};

class OrbExtractor {
 public:
  explicit OrbExtractor(const FeatureConfig& config);

  // gray: 8-bit single channel; valid_mask: empty (all valid) or 8-bit of the same size, 0 = excluded.
  // Throws InputError for an empty or wrongly typed image or a mask of another size. `times`
  // (optional) receives the CPU time of each step.
  FrameFeatures extract(const cv::Mat& gray, const cv::Mat& valid_mask = {}, OrbStepTimes* times = nullptr) const;

  int levels() const { return config_.pyramid_levels; }
  // Scale of level l relative to the finest level (scale_factor^l).
  double level_scale(int level) const { return scales_.at(static_cast<size_t>(level)); }
  const std::vector<double>& level_scales() const { return scales_; }
  // Image pixels per pixel of the finest level for an image this wide: 1, or more for an image
  // wider than FeatureConfig::max_detection_width.
  double detection_scale(int image_width) const;
  // Features wanted at each level (geometric in the level's area, summing to num_features).
  const std::vector<int>& level_targets() const { return targets_; }

 private:
  // Whether a full-resolution image's relative contrast inside `mask` (standard deviation / mean of
  // its grey levels) is below FeatureConfig::clahe_max_contrast.
  bool low_contrast(const cv::Mat& img, const cv::Mat& mask) const;
  // `scale`: image pixels per pixel of `img`.
  std::vector<cv::KeyPoint> detect_level(const cv::Mat& img, const cv::Mat& full_mask, int level, double scale,
                                         OrbStepTimes* times) const;
  // detect_level() and the descriptors of the corners kept (rows of `desc`, in keypoint order).
  std::vector<cv::KeyPoint> describe_level(const cv::Mat& img, const cv::Mat& full_mask, int level, double scale,
                                           cv::Mat& desc, OrbStepTimes* times) const;

  FeatureConfig config_;
  std::vector<double> scales_;
  std::vector<int> targets_;
  std::array<int, 16> half_widths_;  // of the 31x31 orientation disc, per row offset
  std::vector<cv::Ptr<cv::ORB>> descriptors_;  // per level, each for a one-level image: rBRIEF on our levels
};

// Quadtree spreading: keeps at most `target` keypoints, one per quadtree leaf, the strongest in it.
// Exposed for tests. Keypoints are in the coordinates of the region [0,width) x [0,height).
std::vector<cv::KeyPoint> spread_keypoints(std::vector<cv::KeyPoint> keypoints, int width, int height, int target);

}  // namespace qdslam
