// Turns a raw camera image into FrameData: pre-processing (masks, monochrome), ORB features
// spread over the valid pixels, undistorted normalised coordinates, the keypoint grid and the
// relocalisation thumbnail.
#pragma once

#include <opencv2/core.hpp>

#include "core/features/orb_extractor.hpp"
#include "core/geometry/camera.hpp"
#include "core/image/preprocess.hpp"
#include "core/map/frame_data.hpp"

namespace qdslam {

// Thread CPU time of the steps of one build() (ms).
struct FrameBuildTimes {
  double preprocess_ms = 0, orb_ms = 0, rest_ms = 0;  // rest: undistortion, grid, thumbnail
  OrbStepTimes orb;                                   // orb_ms by step
};

class FrameBuilder {
 public:
  // keep_images: see TrackerConfig::keep_images. defer_densification_masks: build() leaves the
  // frames' valid_mask and instrument_mask to with_densification_masks() (FrameData::view_mask).
  FrameBuilder(const PreprocessConfig& preprocess, const FeatureConfig& features, const PinholeCamera& camera,
               bool keep_images = true, bool defer_densification_masks = false);

  // Throws InputError when the image is empty, of an unsupported type or not the calibrated size.
  // `extra_mask` (optional, 0 = excluded) is ANDed with the computed valid mask (e.g. a data set's FOV mask).
  FrameDataPtr build(const cv::Mat& image, std::size_t frame_index, double timestamp,
                     const cv::Mat& extra_mask = {}, FrameBuildTimes* times = nullptr) const;

  // `frame` with its densification masks (valid_mask, instrument_mask) made, when build()
  // deferred them: a copy that shares every other member's data. Otherwise `frame` itself.
  // Thread-safe (the mapping thread calls it for the keyframes tracking sends).
  FrameDataPtr with_densification_masks(const FrameDataPtr& frame) const;

  const PinholeCamera& camera() const { return camera_; }
  const OrbExtractor& extractor() const { return orb_; }

 private:
  Preprocessor preprocess_;
  OrbExtractor orb_;
  PinholeCamera camera_;
  bool keep_images_;
  bool defer_masks_;
};

// Similarity of two thumbnails (zero-mean, unit-norm): in [-1, 1].
double thumbnail_similarity(const cv::Mat& a, const cv::Mat& b);

}  // namespace qdslam
