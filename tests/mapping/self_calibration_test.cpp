// Self-calibration on maps whose truth is known: a wrong focal length and an unmodelled k1 are
// recovered, a right calibration is kept, what the views cannot constrain stays as given, and bad
// input is reported.
#include "core/mapping/self_calibration.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "test_camera.hpp"

namespace qdslam {
namespace {

// The lens: the tests' camera with barrel distortion.
CameraIntrinsics true_intrinsics() {
  CameraIntrinsics k = test::test_intrinsics();
  k.dist = {-0.15, 0, 0, 0, 0};
  return k;
}

using test::look_at;

enum class Motion {
  kOrbit,     // an arc around the scene, the camera turning with it: focal and k1 observable
  kSideways,  // translation only, no rotation: the focal length is not (a critical motion)
};

// A map of `n_cams` keyframes seeing a box of points through the true camera (pixel noise
// `noise_px`), with the poses and points as a SLAM run would hand them over: near the truth.
Map make_map(Motion motion, int n_cams, double noise_px, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const PinholeCamera cam(true_intrinsics());
  const Eigen::Vector3d target(0, 0, 5);
  std::vector<SE3d> poses;
  for (int i = 0; i < n_cams; ++i) {
    const double a = -0.5 + 1.0 * i / std::max(1, n_cams - 1);
    if (motion == Motion::kOrbit) {
      const Eigen::Vector3d c = target + 5.0 * Eigen::Vector3d(std::sin(a), 0.3 * std::sin(2 * a), -std::cos(a));
      poses.push_back(look_at(c, target + Eigen::Vector3d(0.3 * std::sin(3 * a), 0.2 * std::cos(a), 0)));
    } else {
      SE3d T = SE3d::Identity();
      T.translation() = Eigen::Vector3d(2.0 * a, 0.1 * std::sin(5 * a), 0);
      poses.push_back(T);
    }
  }
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < 1500; ++i) points.emplace_back(3.0 * u(rng), 2.2 * u(rng), 5.0 + 1.5 * u(rng));

  Map map;
  std::vector<std::vector<std::pair<KeyframeId, int>>> seen(points.size());
  for (const SE3d& T_w_c : poses) {
    auto f = std::make_shared<FrameData>();
    f->width = cam.width();
    f->height = cam.height();
    f->level_scales = {1.0};
    const KeyframeId id = map.next_keyframe_id();
    for (std::size_t p = 0; p < points.size(); ++p) {
      const auto px = cam.project(T_w_c.inverse() * points[p]);
      if (!px || !cam.in_image(*px, 2.0)) continue;
      const Eigen::Vector2d obs = *px + noise_px * Eigen::Vector2d(g(rng), g(rng));
      f->keypoints.emplace_back(cv::Point2f(static_cast<float>(obs.x()), static_cast<float>(obs.y())), 31.0f);
      f->normalized.emplace_back(0, 0);  // not read by the estimator
      seen[p].emplace_back(id, static_cast<int>(f->keypoints.size()) - 1);
    }
    f->descriptors = cv::Mat::zeros(static_cast<int>(f->keypoints.size()), 32, CV_8U);
    SE3d noisy = T_w_c;
    noisy.translation() += 0.01 * Eigen::Vector3d(g(rng), g(rng), g(rng));
    map.add_keyframe(f, noisy);
  }
  for (std::size_t p = 0; p < points.size(); ++p) {
    if (seen[p].size() < 2) continue;
    const LandmarkId l = map.add_landmark(points[p] + 0.01 * Eigen::Vector3d(g(rng), g(rng), g(rng)), seen[p][0].first);
    for (const auto& [kf, kp] : seen[p]) map.add_observation(l, kf, kp);
  }
  return map;
}

// The calibration a user has: focal 4 % long, no distortion modelled.
CameraIntrinsics wrong_intrinsics() {
  CameraIntrinsics k = true_intrinsics();
  k.fx = k.fy = 520;
  k.dist = {0, 0, 0, 0, 0};
  return k;
}

const IntrinsicsEstimate::Parameter* find(const IntrinsicsEstimate& e, const std::string& name) {
  for (const auto& p : e.parameters)
    if (p.name == name) return &p;
  return nullptr;
}

TEST(SelfCalibration, RecoversAWrongFocalLengthAndAnUnmodelledK1) {
  const Map map = make_map(Motion::kOrbit, 20, 0.5, 1);
  const IntrinsicsEstimate e = estimate_intrinsics(map, PinholeCamera(wrong_intrinsics()));
  ASSERT_TRUE(e.ok) << e.message;
  EXPECT_EQ(e.keyframes, 20);
  const auto* f = find(e, "focal");
  const auto* k1 = find(e, "k1");
  ASSERT_TRUE(f && k1);
  EXPECT_TRUE(f->refined) << f->kept;
  EXPECT_TRUE(k1->refined) << k1->kept;
  EXPECT_NEAR(e.intrinsics.fx, 500.0, 2.5);  // from 520
  EXPECT_DOUBLE_EQ(e.intrinsics.fy, e.intrinsics.fx);
  EXPECT_NEAR(e.intrinsics.dist[0], -0.15, 0.01);
  // The principal point is not asked for and stays.
  EXPECT_EQ(e.intrinsics.cx, 320.0);
  EXPECT_EQ(e.intrinsics.cy, 240.0);
  EXPECT_GT(f->sigma, 0.0);
  EXPECT_LT(f->sigma, 0.005 * 520);
  EXPECT_LT(e.final_rms_px, 0.5 * e.initial_rms_px);
  EXPECT_LT(e.final_rms_px, 1.0);  // the pixel noise: 0.5 px per axis
}

TEST(SelfCalibration, TheStandardDeviationFollowsThePixelNoise) {
  const Map quiet = make_map(Motion::kOrbit, 20, 0.25, 2);
  const Map noisy = make_map(Motion::kOrbit, 20, 1.0, 2);
  const auto a = estimate_intrinsics(quiet, PinholeCamera(wrong_intrinsics()));
  const auto b = estimate_intrinsics(noisy, PinholeCamera(wrong_intrinsics()));
  ASSERT_TRUE(a.ok && b.ok);
  // sigma scales with the noise (4x) up to the Huber weights and the points each frame sees.
  EXPECT_GT(find(b, "focal")->sigma, 2.5 * find(a, "focal")->sigma);
  EXPECT_LT(find(b, "focal")->sigma, 6.0 * find(a, "focal")->sigma);
}

TEST(SelfCalibration, KeepsACalibrationTheMapDoesNotContradict) {
  const Map map = make_map(Motion::kOrbit, 20, 0.5, 3);
  const CameraIntrinsics truth = true_intrinsics();
  const IntrinsicsEstimate e = estimate_intrinsics(map, PinholeCamera(truth));
  ASSERT_TRUE(e.ok) << e.message;
  for (const auto& p : e.parameters) {
    EXPECT_FALSE(p.refined) << p.name;
    EXPECT_EQ(p.kept, "agrees with the given value") << p.name;
    EXPECT_LT(std::abs(p.estimate - p.given), 3.0 * p.sigma) << p.name;
  }
  EXPECT_EQ(e.intrinsics.fx, truth.fx);
  EXPECT_EQ(e.intrinsics.dist[0], truth.dist[0]);
  EXPECT_EQ(e.final_rms_px, e.initial_rms_px);
}

TEST(SelfCalibration, LeavesAFocalLengthPureTranslationCannotFixAtItsGivenValue) {
  const Map map = make_map(Motion::kSideways, 20, 0.5, 4);
  CameraIntrinsics given = true_intrinsics();
  given.fx = given.fy = 520;  // wrong, but this motion cannot tell
  const IntrinsicsEstimate e = estimate_intrinsics(map, PinholeCamera(given));
  ASSERT_TRUE(e.ok) << e.message;
  const auto* f = find(e, "focal");
  ASSERT_TRUE(f);
  EXPECT_FALSE(f->refined);
  EXPECT_EQ(f->kept, "not constrained by the map (sd above the bound)");
  EXPECT_GT(f->sigma, 0.005 * 520);
  EXPECT_EQ(e.intrinsics.fx, 520.0);
}

TEST(SelfCalibration, PrincipalPointAndK2WhenAskedFor) {
  const Map map = make_map(Motion::kOrbit, 24, 0.3, 5);
  CameraIntrinsics given = wrong_intrinsics();
  given.cx += 4;
  SelfCalibrationConfig c;
  c.principal_point = true;
  c.k2 = true;
  const IntrinsicsEstimate e = estimate_intrinsics(map, PinholeCamera(given), c);
  ASSERT_TRUE(e.ok) << e.message;
  for (const char* name : {"focal", "cx", "cy", "k1", "k2"}) EXPECT_TRUE(find(e, name)) << name;
  // Whatever was refined moved towards the truth.
  EXPECT_LT(std::abs(e.intrinsics.fx - 500.0), 5.0);
  EXPECT_LT(std::abs(e.intrinsics.dist[0] + 0.15), 0.03);
  if (find(e, "cx")->refined) {
    EXPECT_LT(std::abs(e.intrinsics.cx - 320.0), 4.0);
  }
}

TEST(SelfCalibration, IsDeterministic) {
  const Map map = make_map(Motion::kOrbit, 12, 0.5, 6);
  const auto a = estimate_intrinsics(map, PinholeCamera(wrong_intrinsics()));
  const auto b = estimate_intrinsics(map, PinholeCamera(wrong_intrinsics()));
  ASSERT_TRUE(a.ok && b.ok);
  EXPECT_EQ(a.intrinsics.fx, b.intrinsics.fx);
  EXPECT_EQ(a.intrinsics.dist[0], b.intrinsics.dist[0]);
  EXPECT_EQ(a.final_rms_px, b.final_rms_px);
}

TEST(SelfCalibration, TooSmallAMapOrNothingToEstimateIsReportedNotThrown) {
  const Map small = make_map(Motion::kOrbit, 5, 0.5, 7);
  const auto e = estimate_intrinsics(small, PinholeCamera(wrong_intrinsics()));
  EXPECT_FALSE(e.ok);
  EXPECT_NE(e.message.find("5 keyframes"), std::string::npos) << e.message;
  EXPECT_NE(e.message.find("min_keyframes"), std::string::npos) << e.message;
  EXPECT_EQ(e.intrinsics.fx, 520.0);

  SelfCalibrationConfig none;
  none.focal = none.k1 = false;
  const auto n = estimate_intrinsics(make_map(Motion::kOrbit, 12, 0.5, 8), PinholeCamera(wrong_intrinsics()), none);
  EXPECT_FALSE(n.ok);
  EXPECT_NE(n.message.find("mapping.self_calibration"), std::string::npos) << n.message;

  const Map empty;
  EXPECT_FALSE(estimate_intrinsics(empty, PinholeCamera(wrong_intrinsics())).ok);

  // Keyframes enough, but no landmark.
  Map bare;
  const Map full = make_map(Motion::kOrbit, 12, 0.5, 9);
  for (const auto& [id, kf] : full.keyframes()) bare.add_keyframe(kf.frame, kf.T_w_c);
  const auto b = estimate_intrinsics(bare, PinholeCamera(wrong_intrinsics()));
  EXPECT_FALSE(b.ok);
  EXPECT_NE(b.message.find("landmark"), std::string::npos) << b.message;
}

}  // namespace
}  // namespace qdslam
