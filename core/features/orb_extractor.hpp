// ORB features spread evenly over the image: an 8-level x1.2 scale pyramid, FAST with an
// adaptive threshold per grid cell, a quadtree that keeps the strongest corner per region, and
// intensity-centroid orientation. OpenCV computes the rBRIEF descriptors for our keypoints.
// Keypoints never lie in masked pixels (specular highlights, outside the endoscope's view).
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <vector>

#include "core/features/feature_config.hpp"

namespace qdslam {

struct FrameFeatures {
  std::vector<cv::KeyPoint> keypoints;  // level-0 pixel coordinates; octave = pyramid level; angle in degrees
  cv::Mat descriptors;                  // keypoints.size() x 32, CV_8U
};

class OrbExtractor {
 public:
  explicit OrbExtractor(const FeatureConfig& config);

  // gray: 8-bit single channel; valid_mask: empty (all valid) or 8-bit of the same size, 0 = excluded.
  // Throws InputError for an empty or wrongly typed image or a mask of another size.
  FrameFeatures extract(const cv::Mat& gray, const cv::Mat& valid_mask = {}) const;

  int levels() const { return config_.pyramid_levels; }
  // Scale of level l relative to level 0 (scale_factor^l).
  double level_scale(int level) const { return scales_.at(static_cast<size_t>(level)); }
  const std::vector<double>& level_scales() const { return scales_; }
  // Features wanted at each level (geometric in the level's area, summing to num_features).
  const std::vector<int>& level_targets() const { return targets_; }

 private:
  std::vector<cv::KeyPoint> detect_level(const cv::Mat& img, const cv::Mat& full_mask, int level) const;

  FeatureConfig config_;
  std::vector<double> scales_;
  std::vector<int> targets_;
  std::array<int, 16> half_widths_;  // of the 31x31 orientation disc, per row offset
  cv::Ptr<cv::ORB> descriptor_;      // one level: computes rBRIEF on each of our pyramid's levels
};

// Quadtree spreading: keeps at most `target` keypoints, one per quadtree leaf, the strongest in it.
// Exposed for tests. Keypoints are in the coordinates of the region [0,width) x [0,height).
std::vector<cv::KeyPoint> spread_keypoints(std::vector<cv::KeyPoint> keypoints, int width, int height, int target);

}  // namespace qdslam
