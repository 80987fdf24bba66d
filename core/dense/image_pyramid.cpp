// Pyramid levels of images and valid masks (see image_pyramid.hpp).
//
// Our own loops rather than cv::pyrDown and cv::erode: those run through OpenCV's parallel_for_,
// whose "inside a parallel region" flag is process-wide — while the densifier's background thread
// (niced) is inside one, every other thread's OpenCV calls run serially, tracking's image
// pyramid included, and the region lasts as long as its slowest (niced) participant. Called for
// every pair, that slowed tracking enough to lose it in a clinical sweep's smoke. These loops
// compute the same filter (5-tap binomial, reflect-101 border, rounded) on the calling thread.
#include "core/dense/image_pyramid.hpp"

#include <algorithm>
#include <cstdint>
#include <vector>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

// Reflect-101 index (cv::BORDER_DEFAULT): -1 -> 1, n -> n - 2.
inline int reflect(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i : 2 * n - 2 - i;
  return i;
}

// The horizontal pass of one row at the even columns x0 <= 2x < 2 x1, whose five taps all lie inside
// the row (no border): with the channel count fixed the compiler unrolls and vectorises it, which
// the border's index table prevents.
template <int CH>
void pyr_row_interior(const std::uint8_t* s, std::uint16_t* o, int x0, int x1) {
  for (int x = x0; x < x1; ++x) {
    const std::uint8_t* p = s + (2 * x - 2) * CH;
    for (int q = 0; q < CH; ++q)
      o[x * CH + q] =
          static_cast<std::uint16_t>(p[q] + 4 * p[CH + q] + 6 * p[2 * CH + q] + 4 * p[3 * CH + q] + p[4 * CH + q]);
  }
}

// One cv::pyrDown step of an 8-bit image with `ch` channels: dst(x, y) = the [1 4 6 4 1]^2 / 256
// weighted sum around src(2x, 2y), rounded.
cv::Mat pyr_down_once(const cv::Mat& src) {
  const int w = src.cols, h = src.rows, ch = src.channels();
  const int dw = (w + 1) / 2, dh = (h + 1) / 2;
  cv::Mat dst(dh, dw, src.type());
  // Horizontal pass at the even columns, every row (at most 16 * 255: fits 16 bits).
  std::vector<std::uint16_t> hrow(static_cast<std::size_t>(h) * dw * ch);
  std::vector<int> cols(static_cast<std::size_t>(dw) * 5);
  for (int x = 0; x < dw; ++x)
    for (int k = -2; k <= 2; ++k) cols[static_cast<std::size_t>(x) * 5 + (k + 2)] = reflect(2 * x + k, w);
  // The columns whose taps need no reflection: 2x - 2 >= 0 and 2x + 2 <= w - 1.
  const int x0 = std::min(1, dw), x1 = std::max(x0, std::min(dw, (w - 3) / 2 + 1));
  const bool fast = ch == 1 || ch == 3;
  for (int y = 0; y < h; ++y) {
    const std::uint8_t* s = src.ptr<std::uint8_t>(y);
    std::uint16_t* o = &hrow[static_cast<std::size_t>(y) * dw * ch];
    const auto through_table = [&](int x) {
      const int* c = &cols[static_cast<std::size_t>(x) * 5];
      for (int q = 0; q < ch; ++q)
        o[x * ch + q] = static_cast<std::uint16_t>(s[c[0] * ch + q] + 4 * s[c[1] * ch + q] + 6 * s[c[2] * ch + q] +
                                                   4 * s[c[3] * ch + q] + s[c[4] * ch + q]);
    };
    int x = 0;
    if (fast) {
      for (; x < x0; ++x) through_table(x);
      if (ch == 1)
        pyr_row_interior<1>(s, o, x0, x1);
      else
        pyr_row_interior<3>(s, o, x0, x1);
      x = x1;
    }
    for (; x < dw; ++x) through_table(x);
  }
  const std::size_t n = static_cast<std::size_t>(dw) * ch;
  for (int y = 0; y < dh; ++y) {
    const std::uint16_t* r[5];
    for (int k = -2; k <= 2; ++k) r[k + 2] = &hrow[static_cast<std::size_t>(reflect(2 * y + k, h)) * n];
    std::uint8_t* d = dst.ptr<std::uint8_t>(y);
    for (std::size_t i = 0; i < n; ++i)
      d[i] = static_cast<std::uint8_t>((r[0][i] + 4 * r[1][i] + 6 * r[2][i] + 4 * r[3][i] + r[4][i] + 128) >> 8);
  }
  return dst;
}

// Minimum over the 5 x 5 square around each pixel (cv::erode with a 5 x 5 rectangle, replicated
// border), subsampled at the even pixels, as 0 / 255.
cv::Mat erode_and_subsample(const cv::Mat& m) {
  const int w = m.cols, h = m.rows, dw = (w + 1) / 2, dh = (h + 1) / 2;
  // Horizontal minimum at the even columns; those whose five taps lie inside the row without a
  // bound check each (x0 <= x < x1, as in pyr_down_once).
  const int x0 = std::min(1, dw), x1 = std::max(x0, std::min(dw, (w - 3) / 2 + 1));
  std::vector<std::uint8_t> hmin(static_cast<std::size_t>(h) * dw);
  for (int y = 0; y < h; ++y) {
    const std::uint8_t* s = m.ptr<std::uint8_t>(y);
    std::uint8_t* o = &hmin[static_cast<std::size_t>(y) * dw];
    const auto clipped = [&](int x) {
      std::uint8_t v = 255;
      for (int k = std::max(0, 2 * x - 2); k <= std::min(w - 1, 2 * x + 2); ++k) v = std::min(v, s[k]);
      return v;
    };
    for (int x = 0; x < x0; ++x) o[x] = clipped(x);
    for (int x = x0; x < x1; ++x) {
      const std::uint8_t* p = s + 2 * x - 2;
      o[x] = std::min({p[0], p[1], p[2], p[3], p[4]});
    }
    for (int x = x1; x < dw; ++x) o[x] = clipped(x);
  }
  // Vertical minimum at the even rows, a row at a time.
  cv::Mat d(dh, dw, CV_8UC1);
  for (int y = 0; y < dh; ++y) {
    std::uint8_t* o = d.ptr<std::uint8_t>(y);
    const int k0 = std::max(0, 2 * y - 2), k1 = std::min(h - 1, 2 * y + 2);
    std::copy_n(&hmin[static_cast<std::size_t>(k0) * dw], dw, o);
    for (int k = k0 + 1; k <= k1; ++k) {
      const std::uint8_t* r = &hmin[static_cast<std::size_t>(k) * dw];
      for (int x = 0; x < dw; ++x) o[x] = std::min(o[x], r[x]);
    }
    for (int x = 0; x < dw; ++x) o[x] = o[x] == 0 ? 0 : 255;
  }
  return d;
}

}  // namespace

cv::Mat pyramid_image(const cv::Mat& image, int level) {
  if (!image.empty() && level > 0 && image.depth() != CV_8U)
    throw InputError("pyramid_image: the image must be 8-bit (got OpenCV depth " + std::to_string(image.depth()) + ")");
  cv::Mat r = image;
  for (int i = 0; i < level && !r.empty(); ++i) r = pyr_down_once(r);
  return r;
}

void pyramid_keypoints(std::vector<cv::KeyPoint>& keypoints, int level) {
  if (level <= 0) return;
  const float s = 1.0f / static_cast<float>(1 << level);
  for (cv::KeyPoint& k : keypoints) {
    k.pt *= s;
    k.size *= s;
  }
}

cv::Mat pyramid_mask(const cv::Mat& valid, int level) {
  cv::Mat m = valid;
  for (int i = 0; i < level && !m.empty(); ++i) m = erode_and_subsample(m);
  return m;
}

}  // namespace qdslam
