// How well a window of the reference image can pin a match along a given image direction.
// ZNCC is blind to a window's mean and to a linear intensity ramp (a shifted ramp is the same ramp
// plus a constant), so what locates a match along the epipolar line is the variance, within the
// window, of the intensity derivative along that line. For additive noise sigma in both images the
// shift estimate then has a standard deviation of about sqrt(2 sigma^2 / V), V being that
// variance summed over the window with the noise's own share removed. Propagating into windows
// where this is large (smooth, shaded tissue) lets the disparity drift along the line; those
// pixels are left as holes, as the paper's are in "regions of extremely homogeneous texture".
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

namespace qdslam {

// Default of DensifyConfig::max_disparity_std_px: matches whose predicted disparity standard
// deviation exceeds it (px) are not accepted.
inline constexpr double kMaxDisparityStdPx = 0.2;

// Standard deviation of additive noise in an 8-bit grey image, robust to texture and edges: the
// median absolute response to Immerkaer's (1996) Laplacian-difference mask, which cancels
// locally linear intensity. `valid` (optional, 0 = ignore) excludes masked pixels.
double estimate_noise_sigma(const cv::Mat& gray, const cv::Mat& valid = {});

class WindowTexture {
 public:
  // `gray`: CV_8UC1; `window`: odd side of the matching window.
  WindowTexture(const cv::Mat& gray, int window, const cv::Mat& valid = {});

  double noise_sigma() const { return sigma_; }
  // Predicted standard deviation (px) of the match of the window centred at (x, y) along unit
  // direction d; infinity where the window holds no structure along d above the noise, or leaves
  // the image.
  double disparity_std(int x, int y, const Eigen::Vector2d& d) const;

 private:
  int width_ = 0, height_ = 0, radius_ = 0;
  double sigma_ = 0.0;
  double noise_share_ = 0.0;  // expected noise part of the summed gradient variance
  std::vector<float> vxx_, vxy_, vyy_;  // windowed, mean-removed sums of gx^2, gx gy, gy^2
};

}  // namespace qdslam
