// Mask coverage (see mask_eval.hpp).
#include "core/eval/mask_eval.hpp"

#include <opencv2/imgproc.hpp>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {

MaskScore& MaskScore::operator+=(const MaskScore& o) {
  frames += o.frames;
  pixels += o.pixels;
  truth += o.truth;
  predicted += o.predicted;
  covered += o.covered;
  beyond += o.beyond;
  return *this;
}

double MaskScore::recall() const { return truth > 0 ? static_cast<double>(covered) / static_cast<double>(truth) : 0.0; }
double MaskScore::predicted_fraction() const {
  return pixels > 0 ? static_cast<double>(predicted) / static_cast<double>(pixels) : 0.0;
}
double MaskScore::beyond_fraction() const {
  return pixels > 0 ? static_cast<double>(beyond) / static_cast<double>(pixels) : 0.0;
}

MaskScore score_mask(const cv::Mat& predicted, const cv::Mat& truth, int margin_px) {
  auto describe = [](const cv::Mat& m) {
    return cv::typeToString(m.type()) + " " + std::to_string(m.cols) + "x" + std::to_string(m.rows);
  };
  if (truth.empty() || truth.type() != CV_8UC1)
    throw InputError("mask score: the true mask must be a non-empty CV_8UC1 image, got " +
                     (truth.empty() ? std::string("an empty one") : describe(truth)));
  if (!predicted.empty() && (predicted.type() != CV_8UC1 || predicted.size() != truth.size()))
    throw InputError("mask score: the predicted mask is " + describe(predicted) + ", the true one " + describe(truth));
  if (margin_px < 0) throw InputError("mask score: the margin must be >= 0 px, got " + std::to_string(margin_px));
  MaskScore s;
  s.frames = 1;
  s.pixels = truth.total();
  cv::Mat near = truth != 0;
  s.truth = static_cast<std::size_t>(cv::countNonZero(near));
  if (predicted.empty()) return s;
  const cv::Mat in = predicted != 0;
  s.predicted = static_cast<std::size_t>(cv::countNonZero(in));
  s.covered = static_cast<std::size_t>(cv::countNonZero(in & near));
  if (margin_px > 0 && s.truth > 0)
    cv::dilate(near, near,
               cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * margin_px + 1, 2 * margin_px + 1)));
  s.beyond = static_cast<std::size_t>(cv::countNonZero(in & ~near));
  return s;
}

}  // namespace qdslam
