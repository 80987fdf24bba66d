// The ncc matcher: fast scores equal the definition, known answers (identical, inverted,
// brightness-changed patches), masks and borders score -1, best_of finds a shifted patch and
// reports the runner-up outside the winner's peak; the plugin loads through the registry.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>

#include "core/base/error.hpp"
#include "core/dense/plugin_registry.hpp"
#include "plugins/ncc/ncc_matcher.hpp"

namespace qdslam {
namespace {

cv::Mat noise_image(int w, int h, unsigned seed, double blur = 1.0) {
  cv::Mat f(h, w, CV_32F);
  cv::setRNGSeed(static_cast<int>(seed));
  cv::randu(f, 0.0, 255.0);
  if (blur > 0) cv::GaussianBlur(f, f, cv::Size(0, 0), blur);
  cv::normalize(f, f, 10, 245, cv::NORM_MINMAX);
  cv::Mat g;
  f.convertTo(g, CV_8U);
  return g;
}

TEST(NccMatcher, FastScoresEqualTheDefinition) {
  const cv::Mat a = noise_image(120, 90, 1), b = noise_image(120, 90, 2);
  // One to three 8-lane blocks per row (full and partial last blocks), and the scalar path (25).
  for (int window : {3, 7, 9, 11, 15, 17, 19, 23, 25}) {
    const NccMatcher m(NccOptions{window, 0.0, 0.0});
    const auto pm = m.prepare(a, {}, b, {});
    std::mt19937 rng(5);
    std::uniform_int_distribution<int> x(0, 119), y(0, 89);
    for (int i = 0; i < 300; ++i) {
      const cv::Point p(x(rng), y(rng)), q(x(rng), y(rng));
      EXPECT_NEAR(pm->score(p, q), ncc_reference(a, b, p, q, window), 1e-5) << window << " " << p << " " << q;
    }
    // Windows that end at the last column and row (the vectorised dot product reads past them).
    const int r = window / 2;
    for (const cv::Point p : {cv::Point(119 - r, 89 - r), cv::Point(119 - r, r), cv::Point(r, 89 - r)})
      for (const cv::Point q : {cv::Point(119 - r, 89 - r), cv::Point(60, 45)})
        EXPECT_NEAR(pm->score(p, q), ncc_reference(a, b, p, q, window), 1e-5) << window << " " << p << " " << q;
  }
}

TEST(NccMatcher, KnownAnswers) {
  const cv::Mat a = noise_image(80, 80, 3);
  cv::Mat brighter, inverted;
  a.convertTo(brighter, CV_8U, 0.5, 60.0);  // gain and offset: ZNCC is invariant
  inverted = 255 - a;
  const NccMatcher m(NccOptions{});
  EXPECT_NEAR(m.prepare(a, {}, a, {})->score({40, 40}, {40, 40}), 1.0f, 1e-6);
  EXPECT_NEAR(m.prepare(a, {}, brighter, {})->score({40, 40}, {40, 40}), 1.0f, 0.01);
  EXPECT_NEAR(m.prepare(a, {}, inverted, {})->score({40, 40}, {40, 40}), -1.0f, 1e-6);
  EXPECT_LT(m.prepare(a, {}, a, {})->score({40, 40}, {45, 40}), 0.5f);
}

TEST(NccMatcher, BordersFlatPatchesAndMasksScoreMinusOne) {
  const cv::Mat a = noise_image(80, 80, 4);
  const NccMatcher m(NccOptions{});
  const auto pm = m.prepare(a, {}, a, {});
  EXPECT_EQ(pm->score({8, 40}, {40, 40}), -1.0f);  // window leaves the image (radius 9)
  EXPECT_EQ(pm->score({40, 40}, {40, 71}), -1.0f);
  EXPECT_GT(pm->score({9, 40}, {9, 40}), 0.99f);

  const cv::Mat flat(80, 80, CV_8UC1, cv::Scalar(100));
  EXPECT_EQ(m.prepare(flat, {}, a, {})->score({40, 40}, {40, 40}), -1.0f);

  cv::Mat valid(80, 80, CV_8UC1, cv::Scalar(255));
  valid.at<std::uint8_t>(40, 40) = 0;  // centre invalid
  valid.at<std::uint8_t>(25, 22) = 0;  // (x 22, y 25): inside the window of (30, 30) only
  const NccMatcher strict_matcher(NccOptions{19, 0.0, 0.0});
  const auto strict = strict_matcher.prepare(a, valid, a, {});
  EXPECT_EQ(strict->score({40, 40}, {40, 40}), -1.0f);
  EXPECT_EQ(strict->score({30, 30}, {30, 30}), -1.0f);  // window touches an invalid pixel
  EXPECT_GT(strict->score({60, 60}, {60, 60}), 0.99f);
  const NccMatcher lenient(NccOptions{19, 0.05, 0.0});
  const auto pl = lenient.prepare(a, valid, a, {});
  EXPECT_EQ(pl->score({40, 40}, {40, 40}), -1.0f);  // the centre must always be valid
  EXPECT_GT(pl->score({30, 30}, {30, 30}), 0.99f);
  // The second image's mask counts too.
  EXPECT_EQ(m.prepare(a, {}, a, valid)->score({40, 40}, {40, 40}), -1.0f);
  EXPECT_EQ(strict_matcher.prepare(a, {}, a, valid)->score({30, 30}, {30, 30}), -1.0f);
}

// A window holding masked pixels (sparkles) is scored over the pixels valid in both windows: the
// score equals the ZNCC of those pixels alone, so a highlight that would dominate the window does
// not change it; beyond max_invalid_fraction, or with too few pixels left, it scores -1.
TEST(NccMatcher, PartialWindowsScoreOverThePixelsValidInBoth) {
  const cv::Mat a = noise_image(100, 100, 8), b = noise_image(100, 100, 9);
  cv::Mat va(100, 100, CV_8UC1, cv::Scalar(255)), vb = va.clone();
  cv::rectangle(va, cv::Rect(45, 45, 3, 3), cv::Scalar(0), cv::FILLED);  // a sparkle left of (50, 50)'s centre
  cv::rectangle(vb, cv::Rect(52, 40, 2, 4), cv::Scalar(0), cv::FILLED);  // another one in the second image
  auto joint_reference = [&](const cv::Mat& x, const cv::Mat& y, cv::Point p, cv::Point q, int r = 9) {
    double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx) {
        if (!va.at<std::uint8_t>(p.y + dy, p.x + dx) || !vb.at<std::uint8_t>(q.y + dy, q.x + dx)) continue;
        const double u = x.at<std::uint8_t>(p.y + dy, p.x + dx), v = y.at<std::uint8_t>(q.y + dy, q.x + dx);
        n += 1;
        sx += u;
        sy += v;
        sxx += u * u;
        syy += v * v;
        sxy += u * v;
      }
    return (n * sxy - sx * sy) / std::sqrt((n * sxx - sx * sx) * (n * syy - sy * sy));
  };
  const NccMatcher m(NccOptions{});
  ASSERT_EQ(m.options().max_invalid_fraction, kDefaultMaxInvalidFraction);
  const auto pm = m.prepare(a, va, b, vb);
  for (const cv::Point p : {cv::Point(50, 50), cv::Point(55, 48), cv::Point(40, 52)})
    for (const cv::Point q : {cv::Point(50, 50), cv::Point(47, 45), cv::Point(60, 40)})
      EXPECT_NEAR(pm->score(p, q), joint_reference(a, b, p, q), 1e-5) << p << " " << q;
  // Other window sizes (one to three vector blocks per row, and the portable sums beyond 24),
  // and windows ending at the last row and column (the vector sums read past them into the padding).
  for (int window : {7, 11, 17, 25}) {
    const auto pw = NccMatcher(NccOptions{window, 0.25, 0.0}).prepare(a, va, b, vb);
    for (const cv::Point p : {cv::Point(49, 47), cv::Point(50, 43), cv::Point(47, 50)})
      EXPECT_NEAR(pw->score(p, p + cv::Point(1, 0)), joint_reference(a, b, p, p + cv::Point(1, 0), window / 2), 1e-5)
          << window << " " << p;
  }
  cv::Mat ve = va.clone();
  ve.at<std::uint8_t>(99, 99) = 0;
  ve.at<std::uint8_t>(95, 92) = 0;
  va = ve;
  const auto pe = m.prepare(a, va, b, vb);
  EXPECT_NEAR(pe->score({90, 90}, {90, 90}), joint_reference(a, b, {90, 90}, {90, 90}), 1e-5);
  // A mask with nothing masked scores as no mask.
  const cv::Mat all_valid(100, 100, CV_8UC1, cv::Scalar(255));
  const auto pa = m.prepare(a, va, b, all_valid), pn = m.prepare(a, va, b, {});
  for (const cv::Point p : {cv::Point(50, 50), cv::Point(49, 47), cv::Point(70, 70)})
    EXPECT_EQ(pa->score(p, p), pn->score(p, p)) << p;
  // Same images, a bright sparkle painted into the first: masked, the score stays 1.
  cv::Mat sparkled = a.clone();
  sparkled(cv::Rect(45, 45, 3, 3)).setTo(255);
  EXPECT_NEAR(m.prepare(sparkled, va, a, {})->score({50, 50}, {50, 50}), 1.0f, 1e-5);
  EXPECT_LT(NccMatcher(NccOptions{19, 0.0, 0.0}).prepare(sparkled, {}, a, {})->score({50, 50}, {50, 50}), 0.99f);
  // A third of the window masked: beyond the default quarter.
  cv::Mat big(100, 100, CV_8UC1, cv::Scalar(255));
  big(cv::Rect(41, 41, 19, 7)).setTo(0);
  EXPECT_EQ(m.prepare(a, big, a, {})->score({50, 50}, {50, 50}), -1.0f);
  // Each window a sixth masked, on opposite sides: together a third, too few joint pixels.
  cv::Mat top(100, 100, CV_8UC1, cv::Scalar(255)), bottom = top.clone();
  top(cv::Rect(41, 41, 19, 3)).setTo(0);
  bottom(cv::Rect(41, 57, 19, 3)).setTo(0);
  EXPECT_GT(m.prepare(a, top, a, {})->score({50, 50}, {50, 50}), 0.99f);
  EXPECT_EQ(m.prepare(a, top, a, bottom)->score({50, 50}, {50, 50}), -1.0f);
}

// The kernels (AVX2 where the CPU has it, SSE2, portable loops) sum integers: the same scores bit
// for bit, for every window width (one to four vector blocks per row and beyond), with sparkled
// masks on either image or both, and at windows that end at the last row and column.
TEST(NccMatcher, KernelsGiveTheSameScores) {
  const int w = 120, h = 90;
  const cv::Mat a = noise_image(w, h, 21), b = noise_image(w, h, 22);
  cv::Mat va(h, w, CV_8UC1, cv::Scalar(255)), vb = va.clone();
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> x(0, w - 1), y(0, h - 1);
  for (int i = 0; i < 150; ++i) {
    va.at<std::uint8_t>(y(rng), x(rng)) = 0;
    vb.at<std::uint8_t>(y(rng), x(rng)) = 0;
  }
  const cv::Mat none;
  int scored = 0;
  for (int window : {3, 7, 9, 15, 17, 19, 23, 25, 31, 33, 41}) {
    using Masks = std::pair<const cv::Mat*, const cv::Mat*>;
    for (const auto& [ma, mb] : {Masks{&va, &vb}, Masks{&va, &none}, Masks{&none, &vb}}) {
      std::unique_ptr<PairMatcher> pm[3];
      const NccKernel kernels[3] = {NccKernel::kAuto, NccKernel::kSse2, NccKernel::kPortable};
      for (int k = 0; k < 3; ++k) pm[k] = NccMatcher(NccOptions{window, 0.25, 0.0, kernels[k]}).prepare(a, *ma, b, *mb);
      const int r = window / 2;
      std::vector<std::pair<cv::Point, cv::Point>> probes;
      for (int i = 0; i < 200; ++i) probes.push_back({{x(rng), y(rng)}, {x(rng), y(rng)}});
      for (const cv::Point p : {cv::Point(w - 1 - r, h - 1 - r), cv::Point(w - 1 - r, r), cv::Point(r, h - 1 - r)})
        probes.push_back({p, cv::Point(w - 1 - r, h - 1 - r)});
      for (const auto& [p, q] : probes) {
        const float s = pm[2]->score(p, q);
        EXPECT_EQ(pm[0]->score(p, q), s) << window << " " << p << " " << q;
        EXPECT_EQ(pm[1]->score(p, q), s) << window << " " << p << " " << q;
        if (s > -1.0f) ++scored;
      }
    }
  }
  // The probes did score windows (a sparkle every ~70 pixels: most of those windows are partial).
  EXPECT_GT(scored, 3000);
}

TEST(NccMatcher, MinStdRejectsAlmostFlatWindows) {
  cv::Mat low = noise_image(80, 80, 6);
  low.convertTo(low, CV_8U, 0.02, 100.0);  // std of a few tenths of a grey level
  EXPECT_GT(NccMatcher(NccOptions{}).prepare(low, {}, low, {})->score({40, 40}, {40, 40}), 0.9f);
  EXPECT_EQ(NccMatcher(NccOptions{19, 0.0, 2.0}).prepare(low, {}, low, {})->score({40, 40}, {40, 40}), -1.0f);
}

TEST(NccMatcher, BestOfFindsTheShiftedPatchAndTheRunnerUp) {
  const cv::Mat a = noise_image(160, 100, 7);
  cv::Mat b;
  const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, -13, 0, 1, 2);  // b(x, y) = a(x + 13, y - 2)
  cv::warpAffine(a, b, shift, a.size());
  const NccMatcher m(NccOptions{});
  const auto pm = m.prepare(a, {}, b, {});
  std::vector<cv::Point> cands;
  for (int x = 20; x < 140; ++x) cands.emplace_back(x, 52);
  const auto best = pm->best_of({80, 50}, cands);
  ASSERT_GE(best.index, 0);
  EXPECT_EQ(cands[static_cast<std::size_t>(best.index)], cv::Point(67, 52));
  EXPECT_GT(best.score, 0.98f);
  EXPECT_LT(best.second_score, 0.6f);  // the +-2 px around the winner do not count
  EXPECT_GT(best.second_score, -1.0f);
  // Same answer as the interface's default loop over score().
  const auto ref = pm->PairMatcher::best_of({80, 50}, cands);
  EXPECT_EQ(ref.index, best.index);
  EXPECT_FLOAT_EQ(ref.second_score, best.second_score);
  EXPECT_EQ(pm->best_of({80, 50}, {}).index, -1);
}

TEST(NccMatcher, RejectsBadSettingsAndImages) {
  EXPECT_THROW(NccMatcher(NccOptions{18, 0.0, 0.0}), ConfigError);
  EXPECT_THROW(NccMatcher(NccOptions{1, 0.0, 0.0}), ConfigError);
  EXPECT_THROW(NccMatcher(NccOptions{19, 1.5, 0.0}), ConfigError);
  const NccMatcher m(NccOptions{});
  const cv::Mat a = noise_image(40, 40, 8);
  EXPECT_THROW(m.prepare(cv::Mat(), {}, a, {}), InputError);
  EXPECT_THROW(m.prepare(cv::Mat(40, 40, CV_8UC3), {}, a, {}), InputError);
  EXPECT_THROW(m.prepare(a, cv::Mat(10, 10, CV_8UC1), a, {}), InputError);
}

TEST(NccPlugin, LoadsThroughTheRegistry) {
  PluginRegistry registry({std::string(QDSLAM_BINARY_DIR) + "/plugins"});
  const PluginInfo info = registry.info("ncc", PluginKind::kMatcher);
  EXPECT_EQ(info.version, "1.0.0");
  ASSERT_EQ(info.parameters.size(), 2u);
  const auto m = registry.create_matcher("ncc", MatcherSettings{7}, {{"max_invalid_fraction", "0.1"}});
  const cv::Mat a = noise_image(60, 60, 9);
  EXPECT_NEAR(m->prepare(a, {}, a, {})->score({30, 30}, {30, 30}), 1.0f, 1e-6);
  EXPECT_THROW(registry.create_matcher("ncc", MatcherSettings{19}, {{"min_std", "-3"}}), ConfigError);
  EXPECT_THROW(registry.create_matcher("ncc", MatcherSettings{19}, {{"bogus", "1"}}), ConfigError);
}

}  // namespace
}  // namespace qdslam
