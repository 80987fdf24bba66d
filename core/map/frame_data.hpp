// The features of one pre-processed frame, built once by tracking and then shared, immutable,
// by the tracker, the map's keyframe and the densifier (std::shared_ptr<const FrameData>).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "core/features/matching.hpp"

namespace qdslam {

using KeyframeId = std::uint32_t;
using LandmarkId = std::uint32_t;
inline constexpr std::uint32_t kNoId = std::numeric_limits<std::uint32_t>::max();

struct FrameData {
  std::size_t frame_index = 0;
  double timestamp = 0.0;
  int width = 0;
  int height = 0;
  std::vector<cv::KeyPoint> keypoints;       // distorted pixel positions in the image
  cv::Mat descriptors;                       // N x 32 CV_8U
  std::vector<Eigen::Vector2d> normalized;   // undistorted normalised coordinates (x/z, y/z) per keypoint
  // Image pixels per pixel of each pyramid level: detection scale x scale_factor^level (the
  // detection scale is 1 unless the frame is wider than FeatureConfig::max_detection_width).
  std::vector<double> level_scales;
  FeatureGrid grid;                          // over `keypoints`
  cv::Mat gray;                              // pre-processed monochrome image (kept for densification)
  // 255 = usable pixel for densification: inside the view, not a highlight or its halo. (Features
  // were detected with a wider specular margin, PreprocessConfig::specular_dilation_px; that mask
  // is not kept.)
  cv::Mat valid_mask;
  // 255 = instrument, on a coarse grid (PreprocessedFrame::instrument_coarse: one pixel per
  // kInstrumentStep-pixel cell, the grown mask); empty when none. The hole filling does not span
  // it. Coarse because a keyframe keeps it: a full-size mask per frame cost the tracking thread a
  // fresh buffer's page faults every frame and the run ~1 MB per keyframe.
  cv::Mat instrument_mask;
  cv::Mat color;                             // BGR image if the source had colour (for coloured clouds)
  // The images above are empty when the run does not densify (TrackerConfig::keep_images).
  // 255 = in view (the field of view, narrowed by a data set's mask) while valid_mask and
  // instrument_mask are still to be made (FrameBuilder::with_densification_masks: tracking defers
  // them to the frames that become keyframes); empty once they are, or when they never will be.
  cv::Mat view_mask;
  std::vector<cv::Vec3b> keypoint_colors;    // BGR at each keypoint if the source had colour (sparse cloud)
  cv::Mat thumbnail;                         // small blurred zero-mean image for relocalisation, CV_32F

  std::size_t size() const { return keypoints.size(); }
  // The scale between consecutive levels, and a level's scale relative to the finest one (what
  // scale invariance reasons with: a landmark's distance range, the level predicted for it).
  double level_ratio() const { return level_scales.size() > 1 ? level_scales[1] / level_scales[0] : 1.2; }
  double relative_scale(int level) const {
    return level_scales[static_cast<std::size_t>(level)] / level_scales.front();
  }
  double sigma2(std::size_t i) const {
    const double s = level_scales[static_cast<std::size_t>(keypoints[i].octave)];
    return s * s;
  }
};

using FrameDataPtr = std::shared_ptr<const FrameData>;

}  // namespace qdslam
