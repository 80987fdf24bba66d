// Noise estimation and the windowed gradient structure of the reference image (see
// window_texture.hpp).
#include "core/dense/window_texture.hpp"

#include <array>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>

namespace qdslam {

double estimate_noise_sigma(const cv::Mat& gray, const cv::Mat& valid) {
  if (gray.empty() || gray.type() != CV_8UC1 || gray.rows < 3 || gray.cols < 3) return 0.0;
  // Response of [1 -2 1; -2 4 -2; 1 -2 1]: integer in [-4080, 4080]; histogram for the median.
  std::vector<std::uint32_t> hist(4081, 0);
  std::size_t n = 0;
  for (int y = 1; y + 1 < gray.rows; ++y) {
    const std::uint8_t* a = gray.ptr<std::uint8_t>(y - 1);
    const std::uint8_t* b = gray.ptr<std::uint8_t>(y);
    const std::uint8_t* c = gray.ptr<std::uint8_t>(y + 1);
    const std::uint8_t* m = valid.empty() ? nullptr : valid.ptr<std::uint8_t>(y);
    for (int x = 1; x + 1 < gray.cols; ++x) {
      if (m && m[x] == 0) continue;
      const int r = a[x - 1] - 2 * a[x] + a[x + 1] - 2 * (b[x - 1] - 2 * b[x] + b[x + 1]) + c[x - 1] - 2 * c[x] + c[x + 1];
      ++hist[static_cast<std::size_t>(std::abs(r))];
      ++n;
    }
  }
  if (n == 0) return 0.0;
  std::size_t acc = 0, median = 0;
  for (; median < hist.size(); ++median) {
    acc += hist[median];
    if (2 * acc >= n) break;
  }
  // The mask's weights square-sum to 36: the response of N(0, s^2) noise is N(0, 36 s^2), whose
  // median absolute value is 0.6745 * 6 s.
  return static_cast<double>(median) / (6.0 * 0.6745);
}

WindowTexture::WindowTexture(const cv::Mat& gray, int window, const cv::Mat& valid)
    : width_(gray.cols), height_(gray.rows), radius_(window / 2) {
  sigma_ = estimate_noise_sigma(gray, valid);
  // Float is exact enough here: window sums of squared derivatives stay below ~2e7.
  cv::Mat gx(gray.size(), CV_32F, cv::Scalar(0)), gy(gray.size(), CV_32F, cv::Scalar(0));
  for (int y = 1; y + 1 < gray.rows; ++y) {
    const std::uint8_t* up = gray.ptr<std::uint8_t>(y - 1);
    const std::uint8_t* row = gray.ptr<std::uint8_t>(y);
    const std::uint8_t* down = gray.ptr<std::uint8_t>(y + 1);
    float* ox = gx.ptr<float>(y);
    float* oy = gy.ptr<float>(y);
    for (int x = 1; x + 1 < gray.cols; ++x) {
      ox[x] = 0.5f * (static_cast<float>(row[x + 1]) - static_cast<float>(row[x - 1]));
      oy[x] = 0.5f * (static_cast<float>(down[x]) - static_cast<float>(up[x]));
    }
  }
  // The matcher leaves masked pixels out of its windows (a highlight's rim is the strongest edge
  // in a window, and it moves with the view): a derivative that reads one is no texture either.
  if (!valid.empty()) {
    cv::Mat usable;
    cv::erode(valid, usable, cv::Mat(), cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
    gx.setTo(0.0f, usable == 0);
    gy.setTo(0.0f, usable == 0);
  }
  const cv::Size k(window, window);
  auto box = [&](const cv::Mat& m) {
    cv::Mat out;
    cv::boxFilter(m, out, CV_32F, k, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
    return out;
  };
  const cv::Mat sx = box(gx), sy = box(gy), sxx = box(gx.mul(gx)), sxy = box(gx.mul(gy)), syy = box(gy.mul(gy));
  const double n = static_cast<double>(window) * window;
  const std::size_t size = static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
  vxx_.assign(size, 0.0f);
  vxy_.assign(size, 0.0f);
  vyy_.assign(size, 0.0f);
  const float inv_n = static_cast<float>(1.0 / n);
  for (int y = 0; y < height_; ++y) {
    const float *ax = sx.ptr<float>(y), *ay = sy.ptr<float>(y), *axx = sxx.ptr<float>(y), *axy = sxy.ptr<float>(y),
                *ayy = syy.ptr<float>(y);
    const std::size_t base = static_cast<std::size_t>(y) * static_cast<std::size_t>(width_);
    for (int x = 0; x < width_; ++x) {
      const std::size_t i = base + static_cast<std::size_t>(x);
      vxx_[i] = axx[x] - ax[x] * ax[x] * inv_n;
      vxy_[i] = axy[x] - ax[x] * ay[x] * inv_n;
      vyy_[i] = ayy[x] - ay[x] * ay[x] * inv_n;
    }
  }
  // A central difference of noise has variance sigma^2 / 2 per pixel.
  noise_share_ = n * sigma_ * sigma_ / 2.0;
}

double WindowTexture::disparity_std(int x, int y, const Eigen::Vector2d& d) const {
  if (x < radius_ || y < radius_ || x + radius_ >= width_ || y + radius_ >= height_)
    return std::numeric_limits<double>::infinity();
  const std::size_t i = static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x);
  const double v = d.x() * d.x() * vxx_[i] + 2.0 * d.x() * d.y() * vxy_[i] + d.y() * d.y() * vyy_[i] - noise_share_;
  if (!(v > 0.0)) return std::numeric_limits<double>::infinity();
  // Noise-free images (sigma 0) are limited by quantisation: 8-bit rounding has variance 1/12.
  const double s2 = std::max(sigma_ * sigma_, 1.0 / 12.0);
  return std::sqrt(2.0 * s2 / v);
}

}  // namespace qdslam
