// Noise estimation and the texture test of propagation: the estimator recovers the noise of smooth
// and shaded images, and the predicted disparity error is small only along directions in which
// the window has structure (not for flat windows or linear ramps, which ZNCC cannot locate).
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "core/dense/window_texture.hpp"

namespace qdslam {
namespace {

cv::Mat to_u8(const cv::Mat& f) {
  cv::Mat g;
  f.convertTo(g, CV_8U);
  return g;
}

cv::Mat noisy(cv::Mat f, double sigma, int seed) {
  cv::Mat n(f.size(), CV_32F);
  cv::setRNGSeed(seed);
  cv::randn(n, 0.0, sigma);
  return f + n;
}

TEST(NoiseSigma, RecoversTheNoiseOfSmoothAndShadedImages) {
  cv::Mat ramp(240, 320, CV_32F);
  for (int y = 0; y < ramp.rows; ++y)
    for (int x = 0; x < ramp.cols; ++x)
      ramp.at<float>(y, x) = 60.0f + 0.3f * x + 0.1f * y + 20.0f * std::sin(x * 0.02f) * std::cos(y * 0.015f);
  for (double sigma : {1.0, 2.0, 4.0}) {
    const double est = estimate_noise_sigma(to_u8(noisy(ramp, sigma, 3)));
    EXPECT_NEAR(est, sigma, 0.2 * sigma + 0.15) << sigma;
  }
  EXPECT_LT(estimate_noise_sigma(to_u8(ramp)), 0.5);
  // Masked pixels are ignored: heavy noise only where the mask is 0.
  cv::Mat mixed = noisy(ramp, 1.0, 4);
  cv::Mat loud = noisy(ramp, 20.0, 5);
  cv::Mat valid(ramp.size(), CV_8UC1, cv::Scalar(255));
  loud(cv::Rect(0, 0, 160, 240)).copyTo(mixed(cv::Rect(0, 0, 160, 240)));
  valid(cv::Rect(0, 0, 162, 240)) = 0;
  EXPECT_NEAR(estimate_noise_sigma(to_u8(mixed), valid), 1.0, 0.35);
  // Unmasked, the loud half shows (the estimator is robust, so it stays well below 20).
  EXPECT_GT(estimate_noise_sigma(to_u8(mixed)), 2.0);
}

TEST(WindowTexture, PredictsSmallErrorsOnlyAlongStructure) {
  // Vertical stripes: intensity varies along x only.
  cv::Mat stripes(120, 160, CV_32F);
  for (int y = 0; y < stripes.rows; ++y)
    for (int x = 0; x < stripes.cols; ++x) stripes.at<float>(y, x) = 128.0f + 60.0f * std::sin(x * 0.7f);
  const WindowTexture t(to_u8(noisy(stripes, 1.0, 6)), 19);
  EXPECT_NEAR(t.noise_sigma(), 1.0, 0.5);
  const double along_x = t.disparity_std(80, 60, {1.0, 0.0});
  const double along_y = t.disparity_std(80, 60, {0.0, 1.0});
  const double diagonal = t.disparity_std(80, 60, Eigen::Vector2d(1.0, 1.0).normalized());
  EXPECT_LT(along_x, 0.02);
  EXPECT_GT(along_y, kMaxDisparityStdPx) << "stripes cannot locate a match along them";
  EXPECT_LT(diagonal, 0.05);
  EXPECT_GT(diagonal, along_x);
  EXPECT_TRUE(std::isinf(t.disparity_std(5, 60, {1.0, 0.0})));  // window leaves the image

  // A linear ramp (any direction) and a flat image: nothing to locate a ZNCC match with.
  cv::Mat ramp(120, 160, CV_32F);
  for (int y = 0; y < ramp.rows; ++y)
    for (int x = 0; x < ramp.cols; ++x) ramp.at<float>(y, x) = 20.0f + 1.2f * x + 0.4f * y;
  const WindowTexture r(to_u8(noisy(ramp, 1.0, 7)), 19);
  EXPECT_GT(r.disparity_std(80, 60, {1.0, 0.0}), kMaxDisparityStdPx);
  const WindowTexture flat(to_u8(noisy(cv::Mat(120, 160, CV_32F, cv::Scalar(100)), 1.5, 8)), 19);
  EXPECT_GT(flat.disparity_std(80, 60, {1.0, 0.0}), kMaxDisparityStdPx);
}

}  // namespace
}  // namespace qdslam
