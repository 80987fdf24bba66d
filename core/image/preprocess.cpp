// Frame pre-processing: specular mask (HSV thresholds), green/blue monochrome and the endoscope's
// field-of-view mask.
#include "core/image/preprocess.hpp"

#include <algorithm>
#include <opencv2/imgproc.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/base/config.hpp"
#include "core/base/error.hpp"

namespace qdslam {
namespace {

// Disc of the given radius (px); empty for radius 0.
cv::Mat disc(int radius) {
  if (radius <= 0) return {};
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
}

std::string describe(const cv::Mat& image) {
  return cv::typeToString(image.type()) + " " + std::to_string(image.cols) + "x" + std::to_string(image.rows);
}

void require_bgr(const cv::Mat& bgr, const char* who) {
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    throw InputError(std::string(who) + ": expected a non-empty CV_8UC3 (BGR) image, got " +
                     (bgr.empty() ? std::string("an empty image") : describe(bgr)));
  }
}

}  // namespace

cv::Mat green_blue_gray(const cv::Mat& bgr) {
  require_bgr(bgr, "green_blue_gray");
  cv::Mat gray(bgr.size(), CV_8UC1);
  const int rows = bgr.rows, cols = bgr.cols;
  for (int y = 0; y < rows; ++y) {
    const uchar* __restrict in = bgr.ptr<uchar>(y);
    uchar* __restrict out = gray.ptr<uchar>(y);
    for (int x = 0; x < cols; ++x) {
      out[x] = static_cast<uchar>((in[3 * x] + in[3 * x + 1] + 1) >> 1);
    }
  }
  return gray;
}

cv::Mat specular_highlights(const cv::Mat& bgr, int max_saturation, int min_value) {
  require_bgr(bgr, "specular_highlights");
  cv::Mat hsv, mask;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  cv::inRange(hsv, cv::Scalar(0, 0, min_value), cv::Scalar(255, max_saturation, 255), mask);
  return mask;
}

cv::Mat field_of_view_mask(const cv::Mat& brightness, int dark_threshold, int erosion_px) {
  if (brightness.empty() || brightness.type() != CV_8UC1) {
    throw InputError("field_of_view_mask: expected a non-empty CV_8UC1 brightness image, got " +
                     (brightness.empty() ? std::string("an empty image") : describe(brightness)));
  }
  const cv::Mat bright = brightness > dark_threshold;
  // The outer borders of the bright regions; filling the one that encloses the most area gives the
  // largest region with its holes filled in one step (and is ~50x faster than labelling with stats).
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(bright, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  cv::Mat fov = cv::Mat::zeros(brightness.size(), CV_8UC1);
  if (contours.empty()) return fov;  // all dark: nothing is in view
  size_t best = 0;
  double best_area = -1.0;
  for (size_t i = 0; i < contours.size(); ++i) {
    const double area = cv::contourArea(contours[i]);
    if (area > best_area) {
      best_area = area;
      best = i;
    }
  }
  cv::drawContours(fov, contours, static_cast<int>(best), cv::Scalar(255), cv::FILLED, cv::LINE_8);
  if (erosion_px > 0) cv::erode(fov, fov, disc(erosion_px));
  return fov;
}

Preprocessor::Preprocessor(PreprocessConfig config) : config_(std::move(config)) {
  validate_config(config_);
  green_blue_ = config_.monochrome == "green_blue";
  specular_kernel_ = disc(config_.specular_dilation_px);
  fov_kernel_ = disc(config_.fov_erosion_px);
}

cv::Mat Preprocessor::full_view(cv::Size size) const {
  std::lock_guard lock(full_view_->mutex);
  if (full_view_->mask.size() != size) full_view_->mask = cv::Mat(size, CV_8UC1, cv::Scalar(255));
  return full_view_->mask;
}

PreprocessedFrame Preprocessor::process(const cv::Mat& image) const {
  if (image.empty()) throw InputError("Preprocessor: received an empty image");
  if (image.depth() != CV_8U) {
    throw InputError("Preprocessor: expected an 8-bit image, received " + describe(image));
  }
  const int channels = image.channels();
  if (channels != 1 && channels != 3 && channels != 4) {
    throw InputError("Preprocessor: expected 1 (grey), 3 (BGR) or 4 (BGRA) channels, received " + describe(image));
  }

  PreprocessedFrame out;
  cv::Mat brightness;  // max(B, G, R), i.e. HSV value
  // The bounding box of the highlight pixels before the dilation (empty: none), and whether any
  // pixel is at or below the field-of-view threshold: the steps below are skipped on frames
  // without any (each is a few passes over a full-size plane and, for the buffers OpenCV
  // allocates, page faults: ~1 ms per HD plane on the development VM).
  cv::Rect highlights;
  bool any_dark = false;
  if (channels == 1) {
    out.gray = image.clone();
    brightness = out.gray;
    // Without colour there is no saturation: brightness alone marks a highlight.
    out.specular_mask = image >= config_.specular_min_value;
    highlights = cv::boundingRect(out.specular_mask);
    double darkest = 0;
    cv::minMaxLoc(image, &darkest);
    any_dark = darkest <= config_.fov_dark_threshold;
  } else {
    cv::Mat bgr;
    if (channels == 4) {
      cv::cvtColor(image, bgr, cv::COLOR_BGRA2BGR);
    } else {
      bgr = image;
    }
    // One pass instead of a full HSV conversion (which cost 25-90 ms per HD frame): V = max(B,G,R),
    // and OpenCV's rounded S = 255 (V - min) / V <= s_max  <=>  510 (V - min) < (2 s_max + 1) V.
    out.gray.create(bgr.size(), CV_8UC1);
    out.specular_mask.create(bgr.size(), CV_8UC1);
    brightness.create(bgr.size(), CV_8UC1);
    const int s_max2 = 2 * config_.specular_max_saturation + 1;
    const int v_min = config_.specular_min_value;
    // Bounds in locals, restrict pointers and no branch around the grey store: the byte stores may
    // alias anything, so with `bgr.cols` in the loop condition it was reloaded for every pixel.
    // The whole pre-processing of a 1280x720 frame went from 2.2-2.5 to 1.55 ms with this.
    const int rows = bgr.rows, cols = bgr.cols;
    for (int y = 0; y < rows; ++y) {
      const uchar* __restrict in = bgr.ptr<uchar>(y);
      uchar* __restrict g = out.gray.ptr<uchar>(y);
      uchar* __restrict m = out.specular_mask.ptr<uchar>(y);
      uchar* __restrict v = brightness.ptr<uchar>(y);
      for (int x = 0; x < cols; ++x) {
        const int b = in[3 * x], gr = in[3 * x + 1], r = in[3 * x + 2];
        const int hi = std::max(b, std::max(gr, r)), lo = std::min(b, std::min(gr, r));
        v[x] = static_cast<uchar>(hi);
        m[x] = (hi >= v_min && 510 * (hi - lo) < s_max2 * hi) ? 255 : 0;
        g[x] = static_cast<uchar>((b + gr + 1) >> 1);  // unconditional (no branch in the loop); BGR2GRAY overwrites it
      }
    }
    highlights = cv::boundingRect(out.specular_mask);
    double darkest = 0;
    cv::minMaxLoc(brightness, &darkest);
    any_dark = darkest <= config_.fov_dark_threshold;
    if (!green_blue_) cv::cvtColor(bgr, out.gray, cv::COLOR_BGR2GRAY);
  }
  // Morphology is skipped where it cannot change anything (no highlight; nothing outside the view):
  // on an HD frame each costs milliseconds of the tracking budget.
  if (!specular_kernel_.empty() && !highlights.empty()) {
    // Only around the highlights: outside their bounding box grown by the kernel's radius the
    // dilated mask stays zero (highlights are small and few: a fraction of the frame's cost).
    const int r = specular_kernel_.cols / 2;
    const cv::Rect& box = highlights;
    const cv::Rect grown = cv::Rect(box.x - r, box.y - r, box.width + 2 * r, box.height + 2 * r) &
                           cv::Rect(0, 0, out.specular_mask.cols, out.specular_mask.rows);
    cv::Mat region = out.specular_mask(grown), dilated;
    cv::dilate(region, dilated, specular_kernel_);
    dilated.copyTo(region);
  }

  if (config_.fov_mask && any_dark) {
    out.fov_mask = field_of_view_mask(brightness, config_.fov_dark_threshold, 0);
    if (!fov_kernel_.empty() && cv::countNonZero(out.fov_mask) < out.fov_mask.rows * out.fov_mask.cols)
      cv::erode(out.fov_mask, out.fov_mask, fov_kernel_);
  } else {
    // Nothing at or below the dark threshold (the largest bright region is the frame itself), or
    // the field-of-view mask is off: the whole frame is in view.
    out.fov_mask = full_view(image.size());
  }
  if (!highlights.empty()) {
    out.valid_mask.create(out.fov_mask.size(), CV_8UC1);  // fov & ~specular in one pass, no temporary
    const int rows = out.valid_mask.rows, cols = out.valid_mask.cols;  // not reloaded per byte stored
    for (int y = 0; y < rows; ++y) {
      const uchar* __restrict f = out.fov_mask.ptr<uchar>(y);
      const uchar* __restrict m = out.specular_mask.ptr<uchar>(y);
      uchar* __restrict v = out.valid_mask.ptr<uchar>(y);
      for (int x = 0; x < cols; ++x) v[x] = static_cast<uchar>(f[x] & ~m[x]);
    }
  } else {
    out.valid_mask = out.fov_mask;  // shares the buffer (see PreprocessedFrame)
  }
  return out;
}

}  // namespace qdslam
