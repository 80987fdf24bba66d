// ORB extraction and matching on synthetic textured images with known geometry.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "core/base/error.hpp"
#include "core/features/matching.hpp"
#include "core/features/orb_extractor.hpp"
#include "features/test_images.hpp"

namespace qdslam {
namespace {

using testing::textured_image;

FeatureConfig small_config() {
  FeatureConfig c;
  c.num_features = 1000;
  return c;
}

TEST(Orb, ExtractsAboutTheRequestedNumber) {
  const OrbExtractor orb(small_config());
  const FrameFeatures f = orb.extract(textured_image(640, 480, 1));
  EXPECT_LE(f.keypoints.size(), 1000u);
  EXPECT_GE(f.keypoints.size(), 700u);
  ASSERT_EQ(f.descriptors.rows, static_cast<int>(f.keypoints.size()));
  EXPECT_EQ(f.descriptors.cols, 32);
  std::set<int> levels;
  for (const auto& kp : f.keypoints) levels.insert(kp.octave);
  EXPECT_EQ(levels.size(), 8u);  // every pyramid level contributes
}

// The levels run as parallel tasks by default; the features must be the serial run's, in the
// same order, whichever thread ran which level — and the step times must count every level.
TEST(Orb, LevelsInParallelGiveTheSerialFeatures) {
  FeatureConfig serial = small_config();
  serial.parallel_levels = false;
  FeatureConfig parallel = small_config();
  ASSERT_TRUE(parallel.parallel_levels);  // the default
  const OrbExtractor a(serial), b(parallel);
  for (int seed = 1; seed <= 3; ++seed) {
    cv::Mat img = textured_image(1280, 720, seed);
    cv::Mat mask(img.size(), CV_8UC1, cv::Scalar(255));
    cv::circle(mask, {400, 300}, 120, cv::Scalar(0), cv::FILLED);
    OrbStepTimes ta, tb;
    const FrameFeatures fa = a.extract(img, mask, &ta), fb = b.extract(img, mask, &tb);
    ASSERT_EQ(fa.keypoints.size(), fb.keypoints.size());
    ASSERT_GT(fa.keypoints.size(), 500u);
    for (std::size_t i = 0; i < fa.keypoints.size(); ++i) {
      EXPECT_EQ(fa.keypoints[i].pt, fb.keypoints[i].pt) << i;
      EXPECT_EQ(fa.keypoints[i].octave, fb.keypoints[i].octave) << i;
      EXPECT_EQ(fa.keypoints[i].angle, fb.keypoints[i].angle) << i;
    }
    EXPECT_EQ(cv::norm(fa.descriptors, fb.descriptors, cv::NORM_HAMMING), 0.0);
    EXPECT_EQ(ta.other_threads_ms, 0.0);  // serial: all on this thread
    EXPECT_GT(ta.fast_ms + ta.descriptor_ms, 0.0);
    EXPECT_GT(tb.fast_ms + tb.descriptor_ms, 0.0);
    // The serial run's levels are timed as their steps, not as the pyramid.
    EXPECT_LT(ta.pyramid_ms, ta.fast_ms + ta.spread_ms + ta.orientation_ms + ta.descriptor_ms);
  }
}

TEST(Orb, LevelTargetsSumToTheTotal) {
  const OrbExtractor orb(small_config());
  int sum = 0;
  for (int t : orb.level_targets()) sum += t;
  EXPECT_EQ(sum, 1000);
  EXPECT_GT(orb.level_targets().front(), orb.level_targets().back());
  EXPECT_NEAR(orb.level_scale(7), std::pow(1.2, 7), 1e-12);
}

TEST(Orb, WideFramesAreDetectedDownscaled) {
  FeatureConfig c = small_config();
  c.max_detection_width = 640;
  c.clahe_clip = 0.0;  // the wide frame would be equalised, the small one not
  const OrbExtractor orb(c);
  EXPECT_DOUBLE_EQ(orb.detection_scale(640), 1.0);
  EXPECT_DOUBLE_EQ(orb.detection_scale(1280), 2.0);
  const cv::Mat small = textured_image(640, 480, 4);
  cv::Mat wide;
  cv::resize(small, wide, {1280, 960}, 0, 0, cv::INTER_LINEAR);
  const FrameFeatures f = orb.extract(wide);
  ASSERT_EQ(f.level_scales.size(), 8u);
  EXPECT_DOUBLE_EQ(f.level_scales[0], 2.0);
  EXPECT_NEAR(f.level_scales[1], 2.4, 1e-12);
  // The same corners as on the small image, in the wide image's coordinates: the detection saw a
  // 640-wide image either way.
  const FrameFeatures g = orb.extract(small);
  EXPECT_DOUBLE_EQ(g.level_scales[0], 1.0);
  ASSERT_GT(g.keypoints.size(), 500u);
  EXPECT_NEAR(static_cast<double>(f.keypoints.size()), static_cast<double>(g.keypoints.size()),
              0.1 * static_cast<double>(g.keypoints.size()));
  int near = 0;
  for (const auto& kp : f.keypoints) {
    ASSERT_GE(kp.pt.x, 0.0f);
    ASSERT_LT(kp.pt.x, 1280.0f);
    ASSERT_LT(kp.pt.y, 960.0f);
    for (const auto& q : g.keypoints) {
      if (q.octave == kp.octave && cv::norm(q.pt * 2.0f - kp.pt) < 3.0f) {
        ++near;
        break;
      }
    }
  }
  EXPECT_GT(near, static_cast<int>(0.7 * static_cast<double>(f.keypoints.size())));
  // Full resolution when asked.
  c.max_detection_width = 0;
  EXPECT_DOUBLE_EQ(OrbExtractor(c).extract(wide).level_scales[0], 1.0);
  c.max_detection_width = 10;
  EXPECT_THROW(OrbExtractor{c}, ConfigError);
}

TEST(Orb, EqualisationFindsCornersInLowContrast) {
  // Texture of a few grey levels on a dark background, as smooth mucosa in shadow, in a frame
  // twice the detection width.
  cv::Mat faint;
  textured_image(640, 480, 5).convertTo(faint, CV_8U, 0.04, 40.0);
  cv::resize(faint, faint, {1280, 960}, 0, 0, cv::INTER_LINEAR);
  FeatureConfig c = small_config();
  c.max_detection_width = 640;
  c.clahe_clip = 0.0;
  const auto plain = OrbExtractor(c).extract(faint).keypoints.size();
  c.clahe_clip = 2.0;
  const auto equalised = OrbExtractor(c).extract(faint).keypoints.size();
  EXPECT_LT(plain, 300u);
  EXPECT_GT(equalised, 700u);
}

TEST(Orb, FullResolutionFramesAreEqualisedOnlyUnderAVeil) {
  FeatureConfig c = small_config();
  c.max_detection_width = 0;  // every frame at full resolution
  auto count = [&c](const cv::Mat& img, double max_contrast) {
    FeatureConfig k = c;
    k.clahe_max_contrast = max_contrast;
    return OrbExtractor(k).extract(img).keypoints.size();
  };
  // Smoke: a bright veil over faint texture (standard deviation / mean ~0.01).
  cv::Mat veiled;
  textured_image(640, 480, 6).convertTo(veiled, CV_8U, 0.05, 170.0);
  EXPECT_LT(count(veiled, 0.0), 300u);
  EXPECT_GT(count(veiled, c.clahe_max_contrast), 700u);
  // A dark scene keeps its relative contrast (~0.3): not equalised, the same corners.
  cv::Mat dark;
  textured_image(640, 480, 7).convertTo(dark, CV_8U, 0.5, 0.0);
  EXPECT_EQ(count(dark, c.clahe_max_contrast), count(dark, 0.0));
}

// Each level-0 keypoint's angle is the intensity centroid's of the disc of radius 15 around it,
// computed here pixel by pixel (the extractor sums 32 pixels at a time).
TEST(Orb, AnglesAreTheIntensityCentroidsOfTheDisc) {
  const cv::Mat img = textured_image(640, 480, 9);
  const FrameFeatures f = OrbExtractor(small_config()).extract(img);
  int checked = 0;
  for (const auto& kp : f.keypoints) {
    if (kp.octave != 0) continue;
    const int cx = cvRound(kp.pt.x), cy = cvRound(kp.pt.y);
    long m01 = 0, m10 = 0;
    for (int dy = -15; dy <= 15; ++dy) {
      const int half = static_cast<int>(std::sqrt(225.0 - dy * dy));
      for (int dx = -half; dx <= half; ++dx) {
        const int v = img.at<std::uint8_t>(cy + dy, cx + dx);
        m10 += dx * v;
        m01 += dy * v;
      }
    }
    float a = static_cast<float>(std::atan2(static_cast<double>(m01), static_cast<double>(m10)) * 180.0 / CV_PI);
    if (a < 0) a += 360.0f;
    ASSERT_EQ(kp.angle, a) << "keypoint at " << kp.pt;
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

TEST(Orb, KeypointsAreSpreadOverTheImage) {
  const OrbExtractor orb(small_config());
  const FrameFeatures f = orb.extract(textured_image(640, 480, 2));
  int cells[4][4] = {};
  for (const auto& kp : f.keypoints) cells[std::min(3, static_cast<int>(kp.pt.y / 120))][std::min(3, static_cast<int>(kp.pt.x / 160))]++;
  for (auto& row : cells)
    for (int c : row) EXPECT_GE(c, 20) << "a 160x120 cell of a uniformly textured image got few keypoints";
}

TEST(Orb, NoKeypointInsideTheMask) {
  const OrbExtractor orb(small_config());
  const cv::Mat img = textured_image(640, 480, 3);
  cv::Mat mask(img.size(), CV_8UC1, cv::Scalar(255));
  cv::circle(mask, {320, 240}, 120, cv::Scalar(0), cv::FILLED);  // a "specular highlight"
  mask(cv::Rect(0, 0, 640, 60)).setTo(0);                           // a dark border
  const FrameFeatures f = orb.extract(img, mask);
  ASSERT_GT(f.keypoints.size(), 300u);
  for (const auto& kp : f.keypoints) {
    ASSERT_GT(mask.at<std::uint8_t>(cvRound(kp.pt.y), cvRound(kp.pt.x)), 0) << kp.pt << " level " << kp.octave;
  }
}

TEST(Orb, FlatImageGivesNoFeaturesAndNoCrash) {
  const OrbExtractor orb(small_config());
  const FrameFeatures f = orb.extract(cv::Mat(480, 640, CV_8UC1, cv::Scalar(128)));
  EXPECT_TRUE(f.keypoints.empty());
  EXPECT_EQ(f.descriptors.rows, 0);
}

TEST(Orb, BadInputIsAnError) {
  const OrbExtractor orb(small_config());
  EXPECT_THROW(orb.extract(cv::Mat()), InputError);
  EXPECT_THROW(orb.extract(cv::Mat(100, 100, CV_8UC3)), InputError);
  EXPECT_THROW(orb.extract(cv::Mat(100, 100, CV_8UC1), cv::Mat(50, 50, CV_8UC1)), InputError);
}

// Matching a rotated and scaled copy: most matches must agree with the known similarity.
void expect_matches_follow(double angle_deg, double scale) {
  const OrbExtractor orb(small_config());
  const cv::Mat a = textured_image(640, 480, 4);
  const cv::Mat M = cv::getRotationMatrix2D({320, 240}, angle_deg, scale);
  cv::Mat b;
  cv::warpAffine(a, b, M, a.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  const FrameFeatures fa = orb.extract(a), fb = orb.extract(b);
  const auto matches = match_brute_force(fa.keypoints, fa.descriptors, fb.keypoints, fb.descriptors);
  ASSERT_GE(matches.size(), 150u);
  int good = 0;
  for (const auto& m : matches) {
    const cv::Point2f p = fa.keypoints[static_cast<size_t>(m.query)].pt;
    const cv::Point2f expected(static_cast<float>(M.at<double>(0, 0) * p.x + M.at<double>(0, 1) * p.y + M.at<double>(0, 2)),
                               static_cast<float>(M.at<double>(1, 0) * p.x + M.at<double>(1, 1) * p.y + M.at<double>(1, 2)));
    if (cv::norm(expected - fb.keypoints[static_cast<size_t>(m.train)].pt) < 4.0) ++good;
  }
  EXPECT_GE(good, 0.9 * matches.size()) << good << " of " << matches.size();
}

TEST(Orb, MatchesSurviveRotation) { expect_matches_follow(35.0, 1.0); }
TEST(Orb, MatchesSurviveScaleChange) { expect_matches_follow(0.0, 1.3); }

TEST(Spread, KeepsTheStrongestPerRegionAndRespectsTheTarget) {
  std::vector<cv::KeyPoint> kps;
  // A tight cluster of 50 weak corners plus one strong corner in it, and 10 isolated corners.
  for (int i = 0; i < 50; ++i) kps.emplace_back(cv::Point2f(10.0f + i * 0.1f, 10.0f), 7.0f, -1.0f, 1.0f);
  kps.emplace_back(cv::Point2f(12.0f, 10.5f), 7.0f, -1.0f, 100.0f);
  for (int i = 0; i < 10; ++i) kps.emplace_back(cv::Point2f(100.0f + i * 50.0f, 200.0f), 7.0f, -1.0f, 5.0f);
  const auto kept = spread_keypoints(kps, 640, 480, 11);
  EXPECT_LE(kept.size(), 11u);
  EXPECT_GE(kept.size(), 10u);
  bool strong = false;
  int isolated = 0;
  for (const auto& k : kept) {
    strong |= k.response == 100.0f;
    isolated += k.pt.y == 200.0f;
  }
  EXPECT_TRUE(strong);
  EXPECT_GE(isolated, 9);
}

TEST(Matching, OrientationFilterDropsInconsistentRotations) {
  std::vector<cv::KeyPoint> q, t;
  std::vector<FeatureMatch> m;
  for (int i = 0; i < 40; ++i) {
    q.emplace_back(cv::Point2f(i, 0), 31, static_cast<float>(i * 7 % 360));
    t.emplace_back(cv::Point2f(i, 0), 31, static_cast<float>((i * 7 + 350) % 360));  // all rotated by 10 deg
    m.push_back({i, i, 10});
  }
  q.emplace_back(cv::Point2f(0, 0), 31, 0.0f);
  t.emplace_back(cv::Point2f(0, 0), 31, 180.0f);  // the outlier
  m.push_back({40, 40, 10});
  filter_by_orientation(m, q, t);
  EXPECT_EQ(m.size(), 40u);
  for (const auto& x : m) EXPECT_NE(x.query, 40);
}

TEST(Matching, HammingDistance) {
  std::uint8_t a[32] = {}, b[32] = {};
  EXPECT_EQ(orb_distance(a, b), 0);
  b[0] = 0xFF;
  b[31] = 0x01;
  EXPECT_EQ(orb_distance(a, b), 9);
}

TEST(Matching, GridQueryEqualsBruteForce) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> ux(0, 639), uy(0, 479);
  std::vector<cv::KeyPoint> kps;
  for (int i = 0; i < 2000; ++i) kps.emplace_back(cv::Point2f(ux(rng), uy(rng)), 31, -1, 0, i % 8);
  const FeatureGrid grid(kps, 640, 480, 20);
  for (int trial = 0; trial < 50; ++trial) {
    const cv::Point2f c(ux(rng), uy(rng));
    const float r = 5.0f + trial;
    auto got = grid.query(c, r, 2, 5);
    std::sort(got.begin(), got.end());
    std::vector<int> want;
    for (int i = 0; i < 2000; ++i) {
      const cv::Point2f d = kps[static_cast<size_t>(i)].pt - c;
      if (d.dot(d) <= r * r && kps[static_cast<size_t>(i)].octave >= 2 && kps[static_cast<size_t>(i)].octave <= 5) want.push_back(i);
    }
    EXPECT_EQ(got, want);
  }
}

}  // namespace
}  // namespace qdslam
