// The paper's patch matcher (§II-D, §II-E): zero-mean normalised cross-correlation (ZNCC) of
// N x N windows, score in [-1, 1]. prepare() precomputes per image the window sums and the
// inverse window norms (running box sums), so that one score costs a single N*N integer dot
// product. Built as a static PIC library so that the densifier tests can use it directly; the
// plugin (plugin.cpp) wraps it for the registry.
#pragma once

#include <memory>

#include "core/dense/plugin_api.hpp"

namespace qdslam {

struct NccOptions {
  int window = 19;  // N (odd, >= 3)
  // Share of invalid pixels (mask 0) a window may cover and still be scored. 0 follows the
  // plugin contract strictly (a window touching an invalid pixel scores -1); the centre pixel
  // must be valid whatever this says.
  double max_invalid_fraction = 0.0;
  // Windows whose intensity standard deviation (grey levels) is below this score -1: ZNCC of a
  // flat patch is undefined, and of an almost flat one is only noise.
  double min_std = 0.0;
};

class NccMatcher final : public Matcher {
 public:
  // Throws ConfigError naming the setting when the window is even or < 3, or a fraction / std is
  // out of range.
  explicit NccMatcher(const NccOptions& options);

  std::unique_ptr<PairMatcher> prepare(const cv::Mat& first, const cv::Mat& first_valid, const cv::Mat& second,
                                       const cv::Mat& second_valid) const override;

  const NccOptions& options() const { return options_; }

 private:
  NccOptions options_;
};

// Straightforward ZNCC of two windows by definition (floating point, no precomputation): the
// reference the fast path is tested against. Returns -1 when a window leaves an image or is flat.
float ncc_reference(const cv::Mat& first, const cv::Mat& second, cv::Point a, cv::Point b, int window);

}  // namespace qdslam
