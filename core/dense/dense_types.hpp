// Small value types shared by the densifier's stages (feature densification, propagation,
// fusion): a match between a reference pixel and the other keyframe, and a depth sample.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>

namespace qdslam {

// A match of integer pixel `first` of the reference (first) image with the second image, where it
// was found at integer pixel `second` and refined to `second_px`; triangulated to `depth` (z in the
// first camera), with `sigma` its predicted standard deviation (pair_context.hpp, kMatchSigmaPx).
struct PixelMatch {
  cv::Point first;
  cv::Point second;
  Eigen::Vector2d second_px = Eigen::Vector2d::Zero();
  float score = -1.0f;
  float depth = 0.0f;
  float sigma = 0.0f;
};

// The depth of one reference pixel estimated by one keyframe pair (pixel = y * width + x), with
// the standard deviation the pair's geometry and the match's precision predict for it (0 =
// unknown: fusion then falls back to the relative bound).
struct DepthSample {
  std::uint32_t pixel = 0;
  float depth = 0.0f;
  float score = 0.0f;
  float sigma = 0.0f;
};

}  // namespace qdslam
