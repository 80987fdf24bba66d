// The zncc_grad matcher plugin through the registry: identity and gain/offset invariance, the
// true shift wins along a segment, contrast inversion scores negative, masks and borders give -1,
// flat windows give -1, scores stay in [-1, 1], and with gradient_weight 0 it is plain ZNCC.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>

#include "core/dense/plugin_registry.hpp"

namespace qdslam {
namespace {

const std::string kRealDir = std::string(QDSLAM_BINARY_DIR) + "/plugins";

PluginRegistry& registry() {
  static PluginRegistry r({kRealDir});
  return r;
}

// Smooth random texture, like tissue at laparoscope scale.
cv::Mat texture(int w, int h, unsigned seed) {
  cv::Mat noise(h, w, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::GaussianBlur(noise, noise, cv::Size(), 2.5);
  cv::normalize(noise, noise, 20, 230, cv::NORM_MINMAX);
  cv::Mat out;
  noise.convertTo(out, CV_8U);
  return out;
}

std::unique_ptr<PairMatcher> prepare(const cv::Mat& a, const cv::Mat& b, const PluginParams& params = {},
                                     const cv::Mat& va = {}, const cv::Mat& vb = {}) {
  static std::vector<std::unique_ptr<Matcher>> keep_alive;  // the pair matcher may refer to its matcher
  keep_alive.push_back(registry().create_matcher("zncc_grad", MatcherSettings{11}, params));
  return keep_alive.back()->prepare(a, va, b, vb);
}

TEST(ZnccGrad, IdenticalWindowsScoreOne) {
  const cv::Mat img = texture(160, 120, 1);
  const auto m = prepare(img, img);
  EXPECT_NEAR(m->score({60, 50}, {60, 50}), 1.0f, 1e-4f);
  EXPECT_NEAR(m->score({20, 100}, {20, 100}), 1.0f, 1e-4f);
}

TEST(ZnccGrad, InvariantToGainAndOffset) {
  const cv::Mat img = texture(160, 120, 2);
  cv::Mat darker;
  img.convertTo(darker, CV_8U, 0.6, 35.0);
  const auto m = prepare(img, darker);
  EXPECT_GT(m->score({80, 60}, {80, 60}), 0.99f);
}

TEST(ZnccGrad, TheTrueShiftWinsAlongASegment) {
  const cv::Mat img = texture(200, 120, 3);
  cv::Mat shifted;  // second(x, y) = first(x - 7, y): pixel a matches a + (7, 0)
  const cv::Mat t = (cv::Mat_<double>(2, 3) << 1, 0, 7, 0, 1, 0);
  cv::warpAffine(img, shifted, t, img.size(), cv::INTER_NEAREST, cv::BORDER_REFLECT);
  // A smooth shading ramp on the second image: what the gradient term is meant to shrug off.
  cv::Mat ramp(img.size(), CV_32F);
  for (int x = 0; x < ramp.cols; ++x) ramp.col(x).setTo(0.7 + 0.5 * x / ramp.cols);
  cv::Mat shaded;
  shifted.convertTo(shaded, CV_32F);
  shaded = shaded.mul(ramp);
  shaded.convertTo(shaded, CV_8U);
  const auto m = prepare(img, shaded);
  for (const cv::Point a : {cv::Point(60, 40), cv::Point(100, 80), cv::Point(140, 60)}) {
    std::vector<cv::Point> segment;
    for (int x = a.x - 20; x <= a.x + 30; ++x) segment.emplace_back(x, a.y);
    const PairMatcher::Best best = m->best_of(a, segment);
    ASSERT_GE(best.index, 0);
    EXPECT_EQ(segment[static_cast<std::size_t>(best.index)], a + cv::Point(7, 0));
    EXPECT_GT(best.score, 0.9f);
    EXPECT_LT(best.second_score, best.score);
  }
}

TEST(ZnccGrad, ContrastInversionScoresNegative) {
  const cv::Mat img = texture(120, 100, 4);
  const cv::Mat inverted = 255 - img;
  EXPECT_LT(prepare(img, inverted)->score({60, 50}, {60, 50}), -0.99f);
}

TEST(ZnccGrad, MasksBordersAndFlatWindowsScoreMinusOne) {
  const cv::Mat img = texture(120, 100, 5);
  cv::Mat valid(img.size(), CV_8U, cv::Scalar(255));
  valid.at<std::uint8_t>(52, 64) = 0;  // inside the 11 x 11 window around (60, 50), not its centre
  const auto masked = prepare(img, img, {}, valid, {});
  EXPECT_EQ(masked->score({60, 50}, {60, 50}), -1.0f);
  EXPECT_GT(masked->score({40, 50}, {40, 50}), 0.99f);  // window clear of the invalid pixel
  const auto m = prepare(img, img);
  EXPECT_EQ(m->score({3, 50}, {60, 50}), -1.0f);        // window leaves the first image
  EXPECT_EQ(m->score({60, 50}, {60, 97}), -1.0f);       // ... or the second
  EXPECT_EQ(m->score({60, 50}, {-5, 200}), -1.0f);      // centre outside
  const cv::Mat flat(100, 120, CV_8U, cv::Scalar(128));
  EXPECT_EQ(prepare(img, flat)->score({60, 50}, {60, 50}), -1.0f);
}

TEST(ZnccGrad, ScoresStayInRange) {
  const cv::Mat a = texture(100, 100, 6), b = texture(100, 100, 7);
  const auto m = prepare(a, b, {{"gradient_weight", "0.8"}, {"smoothing", "0"}});
  std::mt19937 rng(8);
  std::uniform_int_distribution<int> u(0, 99);
  for (int i = 0; i < 2000; ++i) {
    const float s = m->score({u(rng), u(rng)}, {u(rng), u(rng)});
    ASSERT_GE(s, -1.0f);
    ASSERT_LE(s, 1.0f);
  }
}

// ZNCC of two N x N windows by definition, in double.
double zncc_reference(const cv::Mat& a, const cv::Mat& b, cv::Point p, cv::Point q, int n) {
  const int h = n / 2;
  double ma = 0, mb = 0;
  for (int dy = -h; dy <= h; ++dy)
    for (int dx = -h; dx <= h; ++dx) {
      ma += a.at<std::uint8_t>(p.y + dy, p.x + dx);
      mb += b.at<std::uint8_t>(q.y + dy, q.x + dx);
    }
  ma /= n * n;
  mb /= n * n;
  double cross = 0, va = 0, vb = 0;
  for (int dy = -h; dy <= h; ++dy)
    for (int dx = -h; dx <= h; ++dx) {
      const double x = a.at<std::uint8_t>(p.y + dy, p.x + dx) - ma, y = b.at<std::uint8_t>(q.y + dy, q.x + dx) - mb;
      cross += x * y;
      va += x * x;
      vb += y * y;
    }
  return cross / std::sqrt(va * vb);
}

TEST(ZnccGrad, WithoutTheGradientTermItIsZncc) {
  const cv::Mat a = texture(120, 100, 9);
  cv::Mat b;
  cv::GaussianBlur(texture(120, 100, 9), b, cv::Size(3, 3), 0.8);
  cv::addWeighted(b, 0.7, texture(120, 100, 10), 0.3, 0, b);
  const auto zg = prepare(a, b, {{"gradient_weight", "0"}});
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> u(8, 90);
  for (int i = 0; i < 300; ++i) {
    const cv::Point p(u(rng), u(rng)), q(u(rng), u(rng));
    EXPECT_NEAR(zg->score(p, q), zncc_reference(a, b, p, q, 11), 2e-4) << p << " " << q;
  }
}

}  // namespace
}  // namespace qdslam
