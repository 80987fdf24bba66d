// How well a predicted mask (the pre-processing's instrument mask) covers a true one (a data set's
// per-frame instrument masks, e.g. qdslam-synth --clinical's masks/): qdslam-eval masks.
#pragma once

#include <cstddef>
#include <opencv2/core.hpp>

namespace qdslam {

// Pixel counts of one frame, or summed over frames (+=).
struct MaskScore {
  std::size_t frames = 0;
  std::size_t pixels = 0;     // of the frames
  std::size_t truth = 0;      // true pixels
  std::size_t predicted = 0;  // predicted pixels
  std::size_t covered = 0;    // true pixels that are predicted
  // Predicted pixels farther than the margin from every true pixel: what the prediction takes
  // beyond the truth's blended rim (tissue, when the truth is an instrument).
  std::size_t beyond = 0;

  MaskScore& operator+=(const MaskScore& o);
  double recall() const;              // covered / truth; 0 without true pixels
  double predicted_fraction() const;  // of the pixels
  double beyond_fraction() const;     // of the pixels
};

// `predicted` may be empty (nothing predicted); both are CV_8UC1, non-zero = in the mask, of one
// size. `margin_px` >= 0: the disc around the true pixels within which a prediction is not
// counted as beyond. Throws InputError for other types or sizes, or a negative margin.
MaskScore score_mask(const cv::Mat& predicted, const cv::Mat& truth, int margin_px);

}  // namespace qdslam
