// densify_pair on known-answer geometry (a textured plane seen by two cameras, also slanted and
// through a distorting lens) and on degenerate input: every bad case gives an empty result with a
// reason instead of a crash.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <random>

#include "core/dense/densifier.hpp"
#include "core/dense/feature_densify.hpp"
#include "core/dense/image_pyramid.hpp"
#include "core/dense/propagation.hpp"
#include "core/dense/subpixel_refine.hpp"
#include "core/dense/window_texture.hpp"
#include "core/image/preprocess_config.hpp"
#include "dense/dense_test_scene.hpp"
#include "plugins/ncc/ncc_matcher.hpp"

namespace qdslam {
namespace {

using test::PlaneScene;

struct PlanePair {
  PlaneScene scene;
  SE3d T_w_1, T_w_2;
  PairInput input;
};

// The stereo input of `scene` seen from T1 and T2 (`noise` grey levels, seeds 1 and 2), with a
// 16 px grid of keypoints to densify and the depth at the first image's centre as median depth.
PairInput scene_pair(const PlaneScene& scene, const SE3d& T1, const SE3d& T2, double noise = 1.0) {
  const CameraIntrinsics k = scene.intrinsics();
  const PinholeCamera cam(k);
  return {.gray_first = scene.render(T1, noise, 1),
          .valid_first = {},
          .color_first = {},
          .gray_second = scene.render(T2, noise, 2),
          .valid_second = {},
          .cam_first = cam,
          .cam_second = cam,
          .T_second_first = T2.inverse() * T1,
          .features_first = test::grid_keypoints(k.width, k.height, 16),
          .known_points_first = {},
          .median_depth = scene.depth(T1, k.cx, k.cy),
          .rays_first = nullptr,
          .rays_second = nullptr};
}

PlanePair make_pair(double tilt_deg, double baseline, double noise = 1.0, bool flat = false) {
  const CameraIntrinsics k = test::test_intrinsics();
  PlaneScene scene(k, 120.0, 8.0, 2.5, flat);
  const SE3d T1 = test::looking_down({0.0, 0.0, 100.0}, tilt_deg);
  const SE3d T2 = test::looking_down({baseline, 0.0, 100.0}, tilt_deg);
  PairInput in = scene_pair(scene, T1, T2, noise);
  return {std::move(scene), T1, T2, std::move(in)};
}

// RMS and maximum distance of the cloud (first camera) to the world plane z = 0.
std::pair<double, double> plane_error(const PointCloud& c, const SE3d& T_w_1) {
  double sq = 0.0, mx = 0.0;
  for (const auto& p : c.points) {
    const double d = std::abs((T_w_1 * p.cast<double>()).z());
    sq += d * d;
    mx = std::max(mx, d);
  }
  return {std::sqrt(sq / std::max<std::size_t>(1, c.size())), mx};
}

// Median distance of the cloud (first camera) to the world plane z = 0: the typical error, blind
// to the few gross outliers that dominate an RMSE.
double median_plane_error(const PointCloud& c, const SE3d& T_w_1) {
  std::vector<double> d;
  for (const auto& p : c.points) d.push_back(std::abs((T_w_1 * p.cast<double>()).z()));
  if (d.empty()) return std::numeric_limits<double>::infinity();
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

NccMatcher ncc() { return NccMatcher(NccOptions{}); }

TEST(DensifyPair, FrontoParallelPlaneIsReconstructedOnThePlane) {
  PlanePair p = make_pair(0.0, 7.0);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  EXPECT_GT(r.feature_matches, 100u);
  EXPECT_GT(r.propagated, 20000u);  // most of the ~50k overlapping pixels
  ASSERT_EQ(r.cloud_first.size(), r.samples.size());
  ASSERT_EQ(r.cloud_first.colors.size(), r.cloud_first.size());
  const auto [rmse, mx] = plane_error(r.cloud_first, p.T_w_1);
  // 100 mm depth, 7 mm baseline, f = 300: 4.8 mm of depth per pixel of disparity.
  EXPECT_LT(rmse, 0.2) << "max " << mx;
  EXPECT_LT(mx, 1.0);
}

// retriangulate_samples(): at the pose the pair was densified with the depths stay; with the
// baseline 1 % longer (a pure scaling of the translation) every depth grows by 1 %; a pose change
// that moves the epipolar lines by pixels removes the matches it invalidates.
TEST(DensifyPair, RetriangulationFollowsTheNewPose) {
  PlanePair p = make_pair(0.0, 7.0);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  ASSERT_EQ(r.second_px.size(), r.samples.size());
  ASSERT_GT(r.median_depth, 0.0);
  const PinholeCamera& cam = p.input.cam_first;

  std::vector<DepthSample> same = r.samples;
  std::vector<Eigen::Vector2f> same_px = r.second_px;
  EXPECT_LT(retriangulate_samples(cam, nullptr, p.input.T_second_first, r.median_depth, DensifyConfig{}, same, same_px),
            r.samples.size() / 1000 + 1);
  ASSERT_EQ(same.size(), same_px.size());
  std::size_t j = 0;
  for (const DepthSample& s : same) {
    while (r.samples[j].pixel != s.pixel) ++j;  // the order of the kept samples is the original's
    EXPECT_NEAR(s.depth, r.samples[j].depth, 1e-4 * r.samples[j].depth);
  }

  SE3d longer = p.input.T_second_first;
  longer.translation() *= 1.01;
  std::vector<DepthSample> scaled = r.samples;
  std::vector<Eigen::Vector2f> scaled_px = r.second_px;
  retriangulate_samples(cam, nullptr, longer, r.median_depth, DensifyConfig{}, scaled, scaled_px);
  ASSERT_GT(scaled.size(), r.samples.size() * 99 / 100);
  j = 0;
  for (const DepthSample& s : scaled) {
    while (r.samples[j].pixel != s.pixel) ++j;
    EXPECT_NEAR(s.depth, 1.01f * r.samples[j].depth, 1e-3 * r.samples[j].depth);
  }

  // Rotated by 1 deg about the optical axis: points away from the image centre leave their
  // epipolar lines by more than a pixel and go; the scores stay those of the matches kept.
  SE3d turned = p.input.T_second_first;
  turned.linear() = Eigen::AngleAxisd(M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix() * turned.linear();
  std::vector<DepthSample> rot = r.samples;
  std::vector<Eigen::Vector2f> rot_px = r.second_px;
  const std::size_t removed = retriangulate_samples(cam, nullptr, turned, r.median_depth, DensifyConfig{}, rot, rot_px);
  EXPECT_GT(removed, r.samples.size() / 2);
  EXPECT_EQ(rot.size() + removed, r.samples.size());
  j = 0;
  for (const DepthSample& s : rot) {
    while (r.samples[j].pixel != s.pixel) ++j;
    EXPECT_EQ(s.score, r.samples[j].score);
  }

  // Bad input: nothing survives, nothing crashes.
  std::vector<DepthSample> bad = r.samples;
  std::vector<Eigen::Vector2f> bad_px;
  EXPECT_EQ(retriangulate_samples(cam, nullptr, p.input.T_second_first, r.median_depth, DensifyConfig{}, bad, bad_px),
            r.samples.size());
  EXPECT_TRUE(bad.empty());
}

TEST(DensifyPair, SlantedPlaneIsReconstructedOnThePlane) {
  PlanePair p = make_pair(20.0, 7.0);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  EXPECT_GT(r.propagated, 15000u);
  const auto [rmse, mx] = plane_error(r.cloud_first, p.T_w_1);
  EXPECT_LT(rmse, 0.4) << "max " << mx;
  EXPECT_LT(mx, 2.0);
}

// A strongly slanted plane seen from a baseline with a forward component: the two views see every
// window scaled and sheared differently, so unwarped windows lock onto their strongest texture
// instead of their centre. The warped-window refinement (subpixel_refine.hpp) must remove most of
// that error, without losing matches.
TEST(DensifyPair, WarpedRefinementReducesTheErrorOfSlantedForeshortenedWindows) {
  const CameraIntrinsics k = test::test_intrinsics();
  const PlaneScene scene(k, 120.0, 8.0, 1.5);
  const SE3d T1 = test::looking_down({0.0, 0.0, 100.0}, 35.0);
  SE3d T2 = T1;
  T2.translation() += T1.linear() * Eigen::Vector3d(6.0, 1.0, 4.0);  // 4 mm towards the scene
  const PairInput in = scene_pair(scene, T1, T2);
  DensifyConfig plain;
  plain.subpixel_refine = false;
  const PairResult a = densify_pair(in, plain, ncc());
  const PairResult b = densify_pair(in, DensifyConfig{}, ncc());
  ASSERT_TRUE(a.reason.empty()) << a.reason;
  ASSERT_TRUE(b.reason.empty()) << b.reason;
  EXPECT_NE(b.summary.find("refinement:"), std::string::npos) << b.summary;
  EXPECT_GT(b.samples.size(), 20000u);
  EXPECT_GT(static_cast<double>(b.samples.size()), 0.97 * static_cast<double>(a.samples.size()));
  const double plain_mm = median_plane_error(a.cloud_first, T1), refined_mm = median_plane_error(b.cloud_first, T1);
  EXPECT_LT(refined_mm, 0.7 * plain_mm) << "median error: plain " << plain_mm << " mm, refined " << refined_mm << " mm";
  EXPECT_LE(plane_error(b.cloud_first, T1).first, plane_error(a.cloud_first, T1).first);
  // The paper's window size and every row (the defaults before 2026-12-18): the gain as well.
  DensifyConfig full;
  full.refine_window = 19;
  full.refine_stride = 1;
  const PairResult c = densify_pair(in, full, ncc());
  ASSERT_TRUE(c.reason.empty()) << c.reason;
  const double full_mm = median_plane_error(c.cloud_first, T1);
  EXPECT_LT(full_mm, 0.85 * plain_mm) << "median error: plain " << plain_mm << " mm, 19 px every row " << full_mm << " mm";
}

// Coarse to fine (match_level 1): the search and propagation run on the half-size images, each
// match is refined at full size. The samples index the half-size image and a quarter as many
// pixels as at full size are matched; the refinement at full size keeps the median error at
// full-size matching's (here slightly below it), where matching the half-size images alone
// (image_scale 0.5's pairs, refined there) loses about half the precision.
TEST(DensifyPair, CoarseToFineMatchesAQuarterOfThePixelsAtFullSizePrecision) {
  const CameraIntrinsics k = test::test_intrinsics();
  const PlaneScene scene(k, 120.0, 8.0, 1.5);
  const SE3d T1 = test::looking_down({0.0, 0.0, 100.0}, 20.0);
  const SE3d T2 = test::looking_down({7.0, 0.0, 100.0}, 20.0);
  const PinholeCamera cam(k);
  PairInput in = scene_pair(scene, T1, T2);
  DensifyConfig coarse;
  coarse.match_level = 1;
  coarse.window = 9;
  const PairResult full = densify_pair(in, DensifyConfig{}, ncc());
  const PairResult c = densify_pair(in, coarse, ncc());
  ASSERT_TRUE(full.reason.empty()) << full.reason;
  ASSERT_TRUE(c.reason.empty()) << c.reason;
  const PinholeCamera half = cam.pyramid_level(1);
  for (const DepthSample& d : c.samples) ASSERT_LT(d.pixel, static_cast<std::uint32_t>(half.width() * half.height()));
  EXPECT_GT(c.samples.size(), full.samples.size() / 6);
  EXPECT_LT(c.samples.size(), full.samples.size() / 3);
  EXPECT_NE(c.summary.find("refinement:"), std::string::npos) << c.summary;
  // The cloud is built on the half-size grid: each point lies on its half-size pixel's ray.
  ASSERT_EQ(c.cloud_first.size(), c.samples.size());
  for (std::size_t i = 0; i < c.samples.size(); i += 97) {
    const int x = static_cast<int>(c.samples[i].pixel) % half.width(),
              y = static_cast<int>(c.samples[i].pixel) / half.width();
    const auto px = half.project(c.cloud_first.points[i].cast<double>());
    ASSERT_TRUE(px);
    EXPECT_NEAR(px->x(), x, 1e-3);
    EXPECT_NEAR(px->y(), y, 1e-3);
  }
  const double full_mm = median_plane_error(full.cloud_first, T1), coarse_mm = median_plane_error(c.cloud_first, T1);
  // The same pair matched on the half-size images alone (their own refinement).
  PairInput small = in;
  small.gray_first = pyramid_image(in.gray_first, 1);
  small.gray_second = pyramid_image(in.gray_second, 1);
  small.cam_first = small.cam_second = half;
  for (cv::KeyPoint& kp : small.features_first) kp.pt *= 0.5f;
  DensifyConfig small_config = coarse;
  small_config.match_level = 0;
  const PairResult h = densify_pair(small, small_config, ncc());
  ASSERT_TRUE(h.reason.empty()) << h.reason;
  const double half_mm = median_plane_error(h.cloud_first, T1);
  EXPECT_LT(coarse_mm, 1.1 * full_mm) << "median error: full size " << full_mm << " mm, coarse to fine " << coarse_mm;
  EXPECT_LT(coarse_mm, 0.7 * half_mm) << "median error: half size alone " << half_mm << " mm, coarse to fine "
                                      << coarse_mm;
  DensifyConfig bad;
  bad.match_level = 4;
  EXPECT_THROW(densify_pair(in, bad, ncc()), ConfigError);
}

// match_level -1 (the default): frames up to 640 px wide at full size, wider ones on the coarsest
// level at least 320 px wide.
TEST(DensifyPair, AutomaticMatchLevelFollowsTheFrameWidth) {
  const DensifyConfig c;
  ASSERT_EQ(c.match_level, kAutoMatchLevel);
  EXPECT_EQ(resolved_match_level(c, 320), 0);
  EXPECT_EQ(resolved_match_level(c, 640), 0);
  EXPECT_EQ(resolved_match_level(c, 642), 1);  // 321 wide; 161 would be too narrow
  EXPECT_EQ(resolved_match_level(c, 1024), 1);
  EXPECT_EQ(resolved_match_level(c, 1270), 1);  // 635, then 318
  EXPECT_EQ(resolved_match_level(c, 1278), 2);  // 639, then 320 (cv::pyrDown rounds up)
  EXPECT_EQ(resolved_match_level(c, 1280), 2);
  EXPECT_EQ(resolved_match_level(c, 1920), 2);
  EXPECT_EQ(resolved_match_level(c, 2560), 3);
  EXPECT_EQ(resolved_match_level(c, 3840), 3);
  DensifyConfig fixed;
  fixed.match_level = 2;
  EXPECT_EQ(resolved_match_level(fixed, 640), 2);
}

// The pyramid's valid mask: a level pixel is usable only when no masked pixel lies under its
// pyrDown kernel (5 x 5 around pixel 2x).
TEST(DensifyPair, PyramidMaskLeavesOutEveryPixelAMaskedPixelReaches) {
  cv::Mat valid(40, 41, CV_8UC1, cv::Scalar(255));
  valid.at<std::uint8_t>(10, 20) = 0;
  const cv::Mat l1 = pyramid_mask(valid, 1);
  ASSERT_EQ(l1.cols, 21);
  ASSERT_EQ(l1.rows, 20);
  for (int y = 0; y < l1.rows; ++y)
    for (int x = 0; x < l1.cols; ++x) {
      const bool reached = std::abs(2 * x - 20) <= 2 && std::abs(2 * y - 10) <= 2;
      EXPECT_EQ(l1.at<std::uint8_t>(y, x), reached ? 0 : 255) << x << " " << y;
    }
  // Level 2: level 1's masked x 9..11, y 4..6 reach x 4..6 (2x within 2 of them), y 1..4.
  EXPECT_EQ(cv::countNonZero(pyramid_mask(valid, 2) == 0), 12);
  EXPECT_TRUE(pyramid_mask(cv::Mat(), 2).empty());
  EXPECT_EQ(pyramid_image(valid, 0).data, valid.data);
}

// The pyramid's images are cv::pyrDown's to the bit, borders included, for every small width (the
// rows' interior and border columns are computed apart) and for grey, colour and four channels.
TEST(DensifyPair, PyramidImageIsOpenCvsPyrDown) {
  cv::RNG rng(11);
  for (const int type : {CV_8UC1, CV_8UC3, CV_8UC4})
    for (const cv::Size size : {cv::Size(1, 1), cv::Size(2, 3), cv::Size(3, 2), cv::Size(4, 5), cv::Size(5, 4),
                                cv::Size(6, 7), cv::Size(9, 9), cv::Size(41, 17), cv::Size(64, 33)}) {
      cv::Mat image(size, type);
      rng.fill(image, cv::RNG::UNIFORM, 0, 256);
      cv::Mat want = image;
      for (int level = 1; level <= 2; ++level) {
        cv::pyrDown(want, want);
        const cv::Mat got = pyramid_image(image, level);
        ASSERT_EQ(got.size(), want.size()) << size << " level " << level;
        EXPECT_EQ(cv::norm(got, want, cv::NORM_INF), 0.0) << size << " type " << type << " level " << level;
      }
    }
  // The valid mask's level: a 5 x 5 erosion (replicated border) taken at the even pixels, 0 / 255.
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(2, 3), cv::Size(5, 4), cv::Size(6, 7), cv::Size(41, 17)}) {
    cv::Mat valid(size, CV_8UC1);
    rng.fill(valid, cv::RNG::UNIFORM, 0, 256);
    valid = valid > 20;  // mostly valid, a few holes
    cv::Mat eroded;
    cv::erode(valid, eroded, cv::Mat::ones(5, 5, CV_8UC1), {-1, -1}, 1, cv::BORDER_REPLICATE);
    const cv::Mat got = pyramid_mask(valid, 1);
    ASSERT_EQ(got.size(), cv::Size((size.width + 1) / 2, (size.height + 1) / 2));
    for (int y = 0; y < got.rows; ++y)
      for (int x = 0; x < got.cols; ++x)
        EXPECT_EQ(got.at<std::uint8_t>(y, x), eroded.at<std::uint8_t>(2 * y, 2 * x)) << size << " " << x << " " << y;
  }
}

// pyramid_image() computes cv::pyrDown's levels exactly (grey and colour, odd and even sizes).
TEST(DensifyPair, PyramidImageEqualsPyrDown) {
  for (const cv::Size size : {cv::Size(64, 48), cv::Size(67, 45), cv::Size(5, 3)})
    for (int type : {CV_8UC1, CV_8UC3}) {
      cv::Mat img(size, type);
      cv::randu(img, 0, 256);
      cv::Mat expected = img;
      for (int level = 1; level <= 2; ++level) {
        cv::pyrDown(expected, expected);
        const cv::Mat got = pyramid_image(img, level);
        ASSERT_EQ(got.size(), expected.size()) << size << " level " << level;
        ASSERT_EQ(got.type(), expected.type());
        EXPECT_EQ(cv::norm(got, expected, cv::NORM_INF), 0.0) << size << " type " << type << " level " << level;
      }
    }
}

// The refinement's vector kernel (AVX2 gathers where the CPU has them) and the portable code
// sample the same warped windows: the same matches survive and land at the same sub-pixel
// positions up to float summation order. Both layouts of the window (a line along x or along y)
// are exercised: the second pair's baseline is vertical.
TEST(DensifyPair, RefinementKernelsAgree) {
  const CameraIntrinsics k = test::test_intrinsics();
  const PlaneScene scene(k, 120.0, 8.0, 1.5);
  const PinholeCamera cam(k);
  for (const Eigen::Vector3d& baseline : {Eigen::Vector3d(6.0, 1.0, 4.0), Eigen::Vector3d(1.0, 6.0, 2.0)}) {
    const SE3d T1 = test::looking_down({0.0, 0.0, 100.0}, 30.0);
    SE3d T2 = T1;
    T2.translation() += T1.linear() * baseline;
    const cv::Mat g1 = scene.render(T1, 1.0, 1), g2 = scene.render(T2, 1.0, 2);
    const DensifyConfig config;
    const PairGeometry geo(cam, cam, T2.inverse() * T1, std::make_shared<const RayTable>(cam),
                           std::make_shared<const RayTable>(cam));
    const NccMatcher matcher = ncc();
    const cv::Mat all_valid;  // PairContext keeps references: no temporaries
    const auto pm = matcher.prepare(g1, all_valid, g2, all_valid);
    const WindowTexture texture(g1, config.window, all_valid);
    const PairContext ctx(geo, *pm, config, scene.depth(T1, k.cx, k.cy), all_valid, all_valid, &texture);
    RejectCounts counts;
    const PropagationResult prop =
        propagate(ctx, densify_features(ctx, test::grid_keypoints(k.width, k.height, 16), counts));
    ASSERT_GT(prop.matches.size(), 10000u);
    std::vector<PixelMatch> fast = prop.matches, portable = prop.matches;
    RefineCounts cf, cp;
    refine_matches(ctx, g1, g2, fast, cf, nullptr, RefineKernel::kAuto);
    refine_matches(ctx, g1, g2, portable, cp, nullptr, RefineKernel::kPortable);
    EXPECT_GT(cp.refined, prop.matches.size() / 2);
    // A match at a parabola's edge may tip either way; nearly all must agree.
    ASSERT_NEAR(static_cast<double>(fast.size()), static_cast<double>(portable.size()), 1e-3 * portable.size());
    std::size_t i = 0, j = 0, compared = 0, far = 0;
    while (i < fast.size() && j < portable.size()) {
      if (fast[i].first != portable[j].first) {  // one side dropped it: skip it on both lists' orders
        const auto fi = std::find_if(portable.begin() + static_cast<std::ptrdiff_t>(j), portable.end(),
                                     [&](const PixelMatch& m) { return m.first == fast[i].first; });
        if (fi == portable.end()) {
          ++i;
        } else {
          ++j;
        }
        continue;
      }
      ++compared;
      if ((fast[i].second_px - portable[j].second_px).norm() > 1e-3) ++far;
      ++i;
      ++j;
    }
    EXPECT_GT(compared, portable.size() * 99 / 100);
    EXPECT_LT(far, compared / 1000 + 1) << far << " of " << compared << " matches moved by more than 1e-3 px";
  }
}

TEST(DensifyPair, BadRefinementSettingsAreConfigErrors) {
  DensifyConfig c;
  c.refine_window = 10;
  EXPECT_THROW(c.check(), ConfigError);
  c.refine_window = 7;
  c.refine_stride = 4;
  EXPECT_THROW(c.check(), ConfigError);
  c.refine_stride = 3;
  EXPECT_NO_THROW(c.check());
}

TEST(DensifyPair, DistortedUnrectifiedImagesWork) {
  // Second view through a barrel-distorting lens: resample the pinhole rendering at the
  // undistorted position of every distorted pixel (exact for the model), then densify with the
  // distorted camera.
  PlanePair p = make_pair(10.0, 7.0);
  CameraIntrinsics kd = p.scene.intrinsics();
  kd.dist = {-0.12, 0.03, 0.001, -0.0005, 0.0};
  const PinholeCamera dcam(kd);
  const PinholeCamera pcam(p.scene.intrinsics());
  const cv::Mat pinhole = p.scene.render(p.T_w_2, 0.0, 2);
  cv::Mat mapx(pinhole.size(), CV_32F), mapy(pinhole.size(), CV_32F);
  cv::Mat valid(pinhole.size(), CV_8UC1, cv::Scalar(0));  // where the pinhole rendering had data
  for (int y = 0; y < pinhole.rows; ++y)
    for (int x = 0; x < pinhole.cols; ++x) {
      const auto r = dcam.unproject({x, y});
      const auto q = r ? pcam.project(*r) : std::nullopt;
      mapx.at<float>(y, x) = q ? static_cast<float>(q->x()) : -1.0f;
      mapy.at<float>(y, x) = q ? static_cast<float>(q->y()) : -1.0f;
      if (q && pcam.in_image(*q, 1.0)) valid.at<std::uint8_t>(y, x) = 255;
    }
  cv::remap(pinhole, p.input.gray_second, mapx, mapy, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  p.input.cam_second = dcam;
  p.input.valid_second = valid;
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  EXPECT_GT(r.propagated, 15000u);
  const auto [rmse, mx] = plane_error(r.cloud_first, p.T_w_1);
  EXPECT_LT(rmse, 0.4) << "max " << mx;
  EXPECT_LT(mx, 3.0) << "rmse " << rmse;
}

TEST(DensifyPair, MedianDepthFromKnownPoints) {
  PlanePair p = make_pair(0.0, 7.0);
  const double z = p.input.median_depth;
  p.input.median_depth = 0.0;
  for (int i = 0; i < 9; ++i) p.input.known_points_first.emplace_back(0.01 * i, -0.02 * i, z);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  EXPECT_GT(r.propagated, 20000u);
}

TEST(DensifyPair, ZeroBaselineGivesAReason) {
  PlanePair p = make_pair(0.0, 0.0);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  EXPECT_TRUE(r.cloud_first.empty());
  EXPECT_NE(r.reason.find("baseline"), std::string::npos) << r.reason;
}

TEST(DensifyPair, TinyBaselineBelowParallaxGivesAReason) {
  PlanePair p = make_pair(0.0, 0.5);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  EXPECT_TRUE(r.cloud_first.empty());
  EXPECT_NE(r.reason.find("parallax"), std::string::npos) << r.reason;
}

TEST(DensifyPair, NonFinitePoseGivesAReason) {
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    PlanePair p = make_pair(0.0, 7.0);
    p.input.T_second_first.translation().x() = bad;
    const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
    EXPECT_TRUE(r.cloud_first.empty());
    EXPECT_NE(r.reason.find("not finite"), std::string::npos) << r.reason;
  }
}

TEST(DensifyPair, TexturelessImagesGiveAReason) {
  PlanePair p = make_pair(0.0, 7.0, 0.0, true);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  EXPECT_TRUE(r.cloud_first.empty());
  EXPECT_NE(r.reason.find("no seed"), std::string::npos) << r.reason;
}

TEST(DensifyPair, AllSpecularImagesGiveAReason) {
  PlanePair p = make_pair(0.0, 7.0);
  p.input.valid_first = cv::Mat::zeros(p.input.gray_first.size(), CV_8UC1);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  EXPECT_TRUE(r.cloud_first.empty());
  EXPECT_NE(r.reason.find("no seed"), std::string::npos) << r.reason;
}

TEST(DensifyPair, SpecularPatchIsNotMatched) {
  PlanePair p = make_pair(0.0, 7.0);
  cv::Mat valid(p.input.gray_first.size(), CV_8UC1, cv::Scalar(255));
  const cv::Rect hole(100, 80, 60, 50);
  valid(hole) = 0;
  p.input.valid_first = valid;
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  const int w = p.input.gray_first.cols;
  for (const DepthSample& s : r.samples)
    EXPECT_FALSE(hole.contains(cv::Point(static_cast<int>(s.pixel) % w, static_cast<int>(s.pixel) / w)));
}

// Wet tissue glistens: many tiny highlights, at other places in each view. Each sparkle is
// masked with its halo (PreprocessConfig::dense_specular_dilation_px) and the matcher scores a
// window over its unmasked pixels, so the surface between the sparkles is still reconstructed:
// at least 90 % of the surface the same pair covers without sparkles keeps a point within 2 px
// (the sparkles themselves cover 7 % of each image), on the plane. Dropping every window that
// touches a mask grown by the features' margin (the behaviour before) loses most of it.
TEST(DensifyPair, SurfaceBetweenSparklesIsReconstructed) {
  const PlanePair clean = make_pair(0.0, 7.0);
  const PairResult reference = densify_pair(clean.input, DensifyConfig{}, ncc());
  ASSERT_TRUE(reference.reason.empty()) << reference.reason;
  const cv::Size size = clean.input.gray_first.size();
  auto pixels_of = [&](const PairResult& r) {
    cv::Mat m(size, CV_8UC1, cv::Scalar(0));
    for (const DepthSample& smp : r.samples)
      m.at<std::uint8_t>(static_cast<int>(smp.pixel) / size.width, static_cast<int>(smp.pixel) % size.width) = 255;
    return m;
  };
  const cv::Mat reference_pixels = pixels_of(reference);
  const double reference_count = cv::countNonZero(reference_pixels);
  auto sparkle = [](const cv::Mat& image, unsigned seed, int halo, cv::Mat& valid) {
    cv::Mat out = image.clone(), spots(image.size(), CV_8UC1, cv::Scalar(0));
    std::mt19937 rng(seed);
    std::uniform_int_distribution<int> x(0, image.cols - 3), y(0, image.rows - 3);
    for (int i = 0; i < 160; ++i) spots(cv::Rect(x(rng), y(rng), 2, 2)).setTo(255);
    out.setTo(255, spots);
    cv::dilate(spots, spots, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * halo + 1, 2 * halo + 1)));
    valid = 255 - spots;
    return out;
  };
  // Share of the reference's pixels with a point of the sparkled pair within 2 px.
  auto covered = [&](int halo, double max_invalid) {
    PlanePair p = make_pair(0.0, 7.0);
    p.input.gray_first = sparkle(p.input.gray_first, 11, halo, p.input.valid_first);
    p.input.gray_second = sparkle(p.input.gray_second, 12, halo, p.input.valid_second);
    const PairResult r = densify_pair(p.input, DensifyConfig{}, NccMatcher(NccOptions{19, max_invalid, 0.0}));
    if (r.samples.empty()) return 0.0;
    const auto [rmse, mx] = plane_error(r.cloud_first, p.T_w_1);
    EXPECT_LT(rmse, 0.2) << "max " << mx;
    cv::Mat near;
    cv::dilate(pixels_of(r), near, cv::Mat(5, 5, CV_8UC1, cv::Scalar(1)));
    return cv::countNonZero(near & reference_pixels) / reference_count;
  };
  const double per_pixel = covered(PreprocessConfig{}.dense_specular_dilation_px, kDefaultMaxInvalidFraction);
  const double whole_windows = covered(PreprocessConfig{}.specular_dilation_px, 0.0);
  EXPECT_GE(per_pixel, 0.9);
  EXPECT_LT(whole_windows, 0.5);
}

TEST(DensifyPair, MismatchedOrEmptyImagesGiveAReason) {
  PlanePair p = make_pair(0.0, 7.0);
  PairInput small = p.input;
  cv::resize(p.input.gray_second, small.gray_second, cv::Size(160, 120));
  EXPECT_NE(densify_pair(small, DensifyConfig{}, ncc()).reason.find("second image is 160x120"), std::string::npos);
  PairInput empty = p.input;
  empty.gray_first = cv::Mat();
  EXPECT_NE(densify_pair(empty, DensifyConfig{}, ncc()).reason.find("empty"), std::string::npos);
  PairInput bad_mask = p.input;
  bad_mask.valid_second = cv::Mat::zeros(10, 10, CV_8UC1);
  EXPECT_NE(densify_pair(bad_mask, DensifyConfig{}, ncc()).reason.find("mask"), std::string::npos);
  PairInput no_depth = p.input;
  no_depth.median_depth = 0.0;
  EXPECT_NE(densify_pair(no_depth, DensifyConfig{}, ncc()).reason.find("no depth range"), std::string::npos);
}

TEST(DensifyPair, ThrowingMatcherGivesAReason) {
  struct Throwing final : Matcher {
    std::unique_ptr<PairMatcher> prepare(const cv::Mat&, const cv::Mat&, const cv::Mat&, const cv::Mat&) const override {
      throw std::runtime_error("broken plugin");
    }
  };
  PlanePair p = make_pair(0.0, 7.0);
  const PairResult r = densify_pair(p.input, DensifyConfig{}, Throwing{});
  EXPECT_TRUE(r.cloud_first.empty());
  EXPECT_NE(r.reason.find("broken plugin"), std::string::npos) << r.reason;
}

TEST(DensifyPair, ColourIsTakenFromTheColourImage) {
  PlanePair p = make_pair(0.0, 7.0);
  p.input.color_first = cv::Mat(p.input.gray_first.size(), CV_8UC3, cv::Scalar(10, 20, 200));  // BGR
  const PairResult r = densify_pair(p.input, DensifyConfig{}, ncc());
  ASSERT_FALSE(r.cloud_first.empty());
  EXPECT_EQ(r.cloud_first.colors.front(), (Rgb{200, 20, 10}));
  ASSERT_NE(r.cloud_first.scalar("confidence"), nullptr);
}

}  // namespace
}  // namespace qdslam
