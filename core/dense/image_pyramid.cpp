// cv::pyrDown levels of images and valid masks (see image_pyramid.hpp).
#include "core/dense/image_pyramid.hpp"

#include <cstdint>
#include <opencv2/imgproc.hpp>

namespace qdslam {

cv::Mat pyramid_image(const cv::Mat& image, int level) {
  cv::Mat r = image;
  for (int i = 0; i < level && !r.empty(); ++i) {
    cv::Mat d;
    cv::pyrDown(r, d);
    r = d;
  }
  return r;
}

cv::Mat pyramid_mask(const cv::Mat& valid, int level) {
  cv::Mat m = valid;
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5));
  for (int i = 0; i < level && !m.empty(); ++i) {
    cv::Mat eroded;
    cv::erode(m, eroded, kernel, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
    cv::Mat d((m.rows + 1) / 2, (m.cols + 1) / 2, CV_8UC1);
    for (int y = 0; y < d.rows; ++y) {
      const std::uint8_t* src = eroded.ptr<std::uint8_t>(2 * y);
      std::uint8_t* dst = d.ptr<std::uint8_t>(y);
      for (int x = 0; x < d.cols; ++x) dst[x] = src[2 * x] == 0 ? 0 : 255;
    }
    m = d;
  }
  return m;
}

}  // namespace qdslam
