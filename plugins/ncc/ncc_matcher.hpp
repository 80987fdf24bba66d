// The paper's patch matcher (§II-D, §II-E): zero-mean normalised cross-correlation (ZNCC) of
// N x N windows, score in [-1, 1]. prepare() precomputes per image the window sums and the
// inverse window norms (running box sums), so that one score costs a single N*N integer dot
// product. Built as a static PIC library so that the densifier tests can use it directly; the
// plugin (plugin.cpp) wraps it for the registry.
#pragma once

#include <memory>

#include "core/dense/plugin_api.hpp"

namespace qdslam {

// Default share of a window that may be masked: a quarter still leaves 270 of a 19 x 19 window's
// pixels, so a surface sprinkled with small sparkles is matched between them (docs/dense.md).
inline constexpr double kDefaultMaxInvalidFraction = 0.25;

// The scoring kernels: kAuto picks the widest the CPU has (AVX2, else SSE2 on x86-64); the others
// pin one, so that tests compare them. All sum integers: every kernel gives the same scores.
enum class NccKernel { kAuto, kSse2, kPortable };

struct NccOptions {
  int window = 19;  // N (odd, >= 3)
  // Share of invalid pixels (mask 0: specular highlights, outside the field of view) a window may
  // cover and still be scored; such a window is scored over the pixels valid in both windows, its
  // statistics renormalised to them. 0: a window touching an invalid pixel scores -1. The centre
  // pixel must be valid whatever this says.
  double max_invalid_fraction = kDefaultMaxInvalidFraction;
  // Windows whose intensity standard deviation (grey levels) is below this score -1: ZNCC of a
  // flat patch is undefined, and of an almost flat one is only noise.
  double min_std = 0.0;
  NccKernel kernel = NccKernel::kAuto;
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
