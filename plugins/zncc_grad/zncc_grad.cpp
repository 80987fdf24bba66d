// The "zncc_grad" matcher: a patch score for laparoscopic images that leans on structure more
// than on brightness. It blends the ZNCC of intensities (the paper's measure) with the normalised
// correlation of the gradient vector fields,
//   G = sum(gx1 gx2 + gy1 gy2) / sqrt(sum |g1|^2 sum |g2|^2),
// which is invariant to gain and offset like ZNCC but is dominated by edges and texture rather
// than by smooth shading, so a specular sheen or a light fall-off across the window moves it
// less. score = (1 - w) ZNCC + w G lies in [-1, 1] (both terms do, by Cauchy-Schwarz).
// prepare() computes per image, once: Gaussian-smoothed Sobel gradients, window sums via box
// filters, inverse window norms, and a map of windows that are inside the image, free of invalid
// pixels and not flat; a score is then three N x N dot products.
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

#include "core/base/error.hpp"
#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

constexpr const char* kName = "zncc_grad";
// Windows whose intensity or gradient energy is below this (per pixel, grey levels^2) are flat:
// their correlation would be noise.
constexpr double kFlatVariance = 1e-6;

struct Prepared {
  cv::Mat intensity, gx, gy;        // CV_32F
  cv::Mat mean;                     // CV_32F, window mean of intensity
  cv::Mat inv_norm, inv_grad_norm;  // CV_32F, 1 / sqrt(window sums); 0 where not scorable
};

Prepared prepare_image(const cv::Mat& gray, const cv::Mat& valid, int window, double smoothing) {
  if (gray.empty() || gray.type() != CV_8UC1) throw InputError("zncc_grad: images must be non-empty CV_8UC1");
  if (!valid.empty() && (valid.type() != CV_8UC1 || valid.size() != gray.size())) {
    throw InputError("zncc_grad: a valid mask must be CV_8UC1 and the size of its image");
  }
  Prepared p;
  gray.convertTo(p.intensity, CV_32F);
  cv::Mat smooth;  // a new buffer: blurring into a header of p.intensity would blur the intensity too
  if (smoothing > 0.0) {
    cv::GaussianBlur(p.intensity, smooth, cv::Size(), smoothing, smoothing, cv::BORDER_REFLECT);
  } else {
    smooth = p.intensity;
  }
  cv::Sobel(smooth, p.gx, CV_32F, 1, 0, 3, 1.0, 0.0, cv::BORDER_REFLECT);
  cv::Sobel(smooth, p.gy, CV_32F, 0, 1, 3, 1.0, 0.0, cv::BORDER_REFLECT);

  // Window sums in double: sums of squares of 361 pixels lose too much in float.
  const cv::Size box(window, window);
  cv::Mat i64, sum, sq_sum, grad_sq, grad_sum;
  p.intensity.convertTo(i64, CV_64F);
  cv::boxFilter(i64, sum, CV_64F, box, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
  cv::boxFilter(i64.mul(i64), sq_sum, CV_64F, box, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
  cv::Mat gx64, gy64;
  p.gx.convertTo(gx64, CV_64F);
  p.gy.convertTo(gy64, CV_64F);
  cv::boxFilter(gx64.mul(gx64) + gy64.mul(gy64), grad_sum, CV_64F, box, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
  cv::Mat invalid_count;
  if (!valid.empty()) {
    cv::Mat invalid = (valid == 0) / 255;
    cv::boxFilter(invalid, invalid_count, CV_32S, box, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
  }

  const int h = window / 2;
  const double n = static_cast<double>(window) * window;
  p.mean = cv::Mat::zeros(gray.size(), CV_32F);
  p.inv_norm = cv::Mat::zeros(gray.size(), CV_32F);
  p.inv_grad_norm = cv::Mat::zeros(gray.size(), CV_32F);
  for (int y = h; y < gray.rows - h; ++y) {
    for (int x = h; x < gray.cols - h; ++x) {
      if (!invalid_count.empty() && invalid_count.at<int>(y, x) != 0) continue;
      const double s = sum.at<double>(y, x);
      const double var = sq_sum.at<double>(y, x) - s * s / n;
      const double g = grad_sum.at<double>(y, x);
      if (var <= kFlatVariance * n || g <= kFlatVariance * n) continue;
      p.mean.at<float>(y, x) = static_cast<float>(s / n);
      p.inv_norm.at<float>(y, x) = static_cast<float>(1.0 / std::sqrt(var));
      p.inv_grad_norm.at<float>(y, x) = static_cast<float>(1.0 / std::sqrt(g));
    }
  }
  return p;
}

class ZnccGradPair final : public PairMatcher {
 public:
  ZnccGradPair(Prepared first, Prepared second, int window, float weight)
      : a_(std::move(first)), b_(std::move(second)), half_(window / 2), weight_(weight) {}

  float score(cv::Point a, cv::Point b) const override {
    if (!inside(a_, a) || !inside(b_, b)) return -1.0f;
    const float ia = a_.inv_norm.at<float>(a), ib = b_.inv_norm.at<float>(b);
    if (ia == 0.0f || ib == 0.0f) return -1.0f;  // invalid pixel in a window, or flat
    const float ma = a_.mean.at<float>(a), mb = b_.mean.at<float>(b);
    double cross = 0.0, grad = 0.0;
    for (int dy = -half_; dy <= half_; ++dy) {
      const float* pa = a_.intensity.ptr<float>(a.y + dy) + a.x;
      const float* pb = b_.intensity.ptr<float>(b.y + dy) + b.x;
      const float* gxa = a_.gx.ptr<float>(a.y + dy) + a.x;
      const float* gxb = b_.gx.ptr<float>(b.y + dy) + b.x;
      const float* gya = a_.gy.ptr<float>(a.y + dy) + a.x;
      const float* gyb = b_.gy.ptr<float>(b.y + dy) + b.x;
      float row_cross = 0.0f, row_grad = 0.0f;
      for (int dx = -half_; dx <= half_; ++dx) {
        row_cross += (pa[dx] - ma) * (pb[dx] - mb);
        row_grad += gxa[dx] * gxb[dx] + gya[dx] * gyb[dx];
      }
      cross += row_cross;
      grad += row_grad;
    }
    const double zncc = cross * ia * ib;
    const double g = grad * a_.inv_grad_norm.at<float>(a) * b_.inv_grad_norm.at<float>(b);
    const double s = (1.0 - weight_) * zncc + weight_ * g;
    return static_cast<float>(std::clamp(s, -1.0, 1.0));
  }

 private:
  static bool inside(const Prepared& p, cv::Point q) {
    return q.x >= 0 && q.y >= 0 && q.x < p.intensity.cols && q.y < p.intensity.rows;
  }

  Prepared a_, b_;
  int half_;
  float weight_;
};

class ZnccGrad final : public Matcher {
 public:
  ZnccGrad(int window, double weight, double smoothing) : window_(window), weight_(weight), smoothing_(smoothing) {}

  std::unique_ptr<PairMatcher> prepare(const cv::Mat& first, const cv::Mat& first_valid, const cv::Mat& second,
                                       const cv::Mat& second_valid) const override {
    return std::make_unique<ZnccGradPair>(prepare_image(first, first_valid, window_, smoothing_),
                                          prepare_image(second, second_valid, window_, smoothing_), window_,
                                          static_cast<float>(weight_));
  }

 private:
  int window_;
  double weight_;
  double smoothing_;
};

std::vector<PluginParameter> parameters() {
  return {
      {"gradient_weight", "0.5", "w in score = (1 - w) ZNCC(intensity) + w G(gradients), [0, 1]"},
      {"smoothing", "1", "Gaussian sigma (px) before the Sobel gradients, 0 = none, [0, 5]"},
  };
}

std::unique_ptr<Matcher> create(const MatcherSettings& settings, const PluginParams& params) {
  check_param_keys(kName, params, parameters());
  if (settings.window < 3 || settings.window % 2 == 0) {
    throw ConfigError("window: value " + std::to_string(settings.window) + " must be odd and at least 3");
  }
  return std::make_unique<ZnccGrad>(settings.window, param_double(params, "gradient_weight", 0.5, 0.0, 1.0),
                                    param_double(params, "smoothing", 1.0, 0.0, 5.0));
}

const PluginDescriptor kDescriptor = [] {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = kName;
  d.kind = PluginKind::kMatcher;
  d.version = "1.0.0";
  d.description =
      "ZNCC of intensities blended with the normalised correlation of gradient vectors (robust to gain, offset "
      "and smooth shading changes), score in [-1, 1]";
  d.parameters = &parameters;
  d.create_matcher = &create;
  return d;
}();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
