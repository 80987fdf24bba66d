// Pose-only optimisation: exp maps, analytic vs numerical Jacobian, exact recovery, outlier
// rejection, points behind the camera, degenerate and non-finite input, determinism.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "core/tracking/pose_optimizer.hpp"

namespace qdslam {
namespace {

constexpr double kFx = 520.0, kFy = 515.0;

SE3d make_pose(const Eigen::Vector3d& w, const Eigen::Vector3d& t) {
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(w.norm(), w.norm() > 0 ? w.normalized() : Eigen::Vector3d::UnitX()).toRotationMatrix();
  T.translation() = t;
  return T;
}

double rotation_error(const SE3d& a, const SE3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

struct Scene {
  SE3d T_c_w;
  std::vector<PoseObservation> obs;
  std::vector<char> is_outlier;
};

// n points 2..8 units in front of the camera, within a ~60 degree field of view; `outlier_ratio` of
// them get a random measurement; inliers get Gaussian pixel noise of `noise_px` (times sigma).
Scene make_scene(int n, double outlier_ratio, double noise_px, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  Scene s;
  s.T_c_w = make_pose(Eigen::Vector3d(0.3, -0.2, 0.1), Eigen::Vector3d(0.5, -0.3, 1.0));
  const SE3d T_w_c = s.T_c_w.inverse();
  for (int i = 0; i < n; ++i) {
    const double z = 5.0 + 3.0 * u(rng);
    const Eigen::Vector3d pc(0.55 * z * u(rng), 0.45 * z * u(rng), z);
    PoseObservation o;
    o.p_w = T_w_c * pc;
    o.sigma = (i % 3 == 0) ? 1.2 : 1.0;
    o.xn = Eigen::Vector2d(pc.x() / z + noise_px * o.sigma * g(rng) / kFx, pc.y() / z + noise_px * o.sigma * g(rng) / kFy);
    const bool outlier = u(rng) * 0.5 + 0.5 < outlier_ratio;
    if (outlier) o.xn = Eigen::Vector2d(0.55 * u(rng), 0.45 * u(rng));
    s.obs.push_back(o);
    s.is_outlier.push_back(outlier ? 1 : 0);
  }
  return s;
}

SE3d perturb(const SE3d& T, double rot, double trans) {
  return make_pose(Eigen::Vector3d(rot, -0.7 * rot, 0.5 * rot), Eigen::Vector3d(trans, 0.6 * trans, -0.8 * trans)) * T;
}

TEST(PoseOptimizerExp, So3MatchesAngleAxisOnBothBranches) {
  for (double angle : {0.0, 1e-9, 5e-5, 1.5e-4, 0.3, 2.0, 3.1}) {
    const Eigen::Vector3d axis = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
    const Eigen::Matrix3d R = detail::so3_exp(angle * axis);
    const Eigen::Matrix3d ref = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
    EXPECT_LT((R - ref).norm(), 1e-14) << angle;
  }
}

TEST(PoseOptimizerExp, Se3TranslationIsContinuousAcrossSmallAngleBranch) {
  const Eigen::Vector3d axis = Eigen::Vector3d(0.2, 0.9, -0.4).normalized();
  detail::Vector6d a, b;
  a << 0.3, -0.2, 0.5, (1e-4 * (1 - 1e-9)) * axis;
  b << 0.3, -0.2, 0.5, (1e-4 * (1 + 1e-9)) * axis;
  EXPECT_LT((detail::se3_exp(a).matrix() - detail::se3_exp(b).matrix()).norm(), 1e-12);
  // exp of a pure rotation about a fixed axis composes additively.
  detail::Vector6d c = detail::Vector6d::Zero(), d = detail::Vector6d::Zero();
  c.tail<3>() = 0.4 * axis;
  d.tail<3>() = 0.8 * axis;
  EXPECT_TRUE((detail::se3_exp(c) * detail::se3_exp(c)).matrix().isApprox(detail::se3_exp(d).matrix(), 1e-14));
}

TEST(PoseOptimizerJacobian, AnalyticMatchesCentralDifferences) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 20; ++k) {
    const SE3d T = make_pose(Eigen::Vector3d(u(rng), u(rng), u(rng)), Eigen::Vector3d(u(rng), u(rng), u(rng)));
    const Eigen::Vector3d pc(u(rng), u(rng), 3.0 + u(rng));
    const Eigen::Vector3d p_w = T.inverse() * pc;
    const Eigen::Vector2d xn(0.1 * u(rng), 0.1 * u(rng));
    const double sigma = 1.44;
    const Eigen::Matrix<double, 2, 6> J = detail::pose_jacobian(T * p_w, kFx, kFy, sigma);
    Eigen::Matrix<double, 2, 6> Jn;
    const double h = 1e-6;
    for (int j = 0; j < 6; ++j) {
      detail::Vector6d d = detail::Vector6d::Zero();
      d[j] = h;
      const Eigen::Vector2d rp = detail::pose_residual(detail::se3_exp(d) * T * p_w, xn, kFx, kFy, sigma);
      const Eigen::Vector2d rm = detail::pose_residual(detail::se3_exp(-d) * T * p_w, xn, kFx, kFy, sigma);
      Jn.col(j) = (rp - rm) / (2 * h);
    }
    EXPECT_LT((J - Jn).norm(), 1e-6 * J.norm()) << "sample " << k << "\n" << J << "\n" << Jn;
  }
}

TEST(PoseOptimizer, RecoversExactPoseFromPerturbedStart) {
  const Scene s = make_scene(300, 0.0, 0.0, 1);
  const SE3d start = perturb(s.T_c_w, 0.05, 0.15);
  const PoseOptimizationResult r = optimize_pose(start, s.obs, kFx, kFy);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.inliers, 300);
  EXPECT_LT(rotation_error(r.T_c_w, s.T_c_w), 1e-6);
  EXPECT_LT((r.T_c_w.translation() - s.T_c_w.translation()).norm(), 1e-6);
  EXPECT_LT(r.final_rms_px, 1e-6);
}

TEST(PoseOptimizer, RejectsGrossOutliers) {
  const Scene s = make_scene(300, 0.3, 0.5, 2);
  const SE3d start = perturb(s.T_c_w, 0.03, 0.1);
  const PoseOptimizationResult r = optimize_pose(start, s.obs, kFx, kFy);
  ASSERT_TRUE(r.ok);
  int outliers = 0, flagged = 0, inliers = 0, kept = 0;
  for (std::size_t i = 0; i < s.obs.size(); ++i) {
    if (s.is_outlier[i]) {
      ++outliers;
      flagged += r.inlier[i] ? 0 : 1;
    } else {
      ++inliers;
      kept += r.inlier[i] ? 1 : 0;
    }
  }
  ASSERT_GT(outliers, 60);
  EXPECT_GE(flagged, 0.95 * outliers);
  EXPECT_GE(kept, 0.9 * inliers);  // chi2 at 95%: about 5% of the true inliers fall outside
  EXPECT_LT(rotation_error(r.T_c_w, s.T_c_w), 2e-3);
  EXPECT_LT((r.T_c_w.translation() - s.T_c_w.translation()).norm(), 1e-2);
  EXPECT_LT(r.final_rms_px, 1.0);
}

TEST(PoseOptimizer, FlagsPointsBehindTheCamera) {
  Scene s = make_scene(100, 0.0, 0.0, 3);
  const SE3d T_w_c = s.T_c_w.inverse();
  // Mirror some points behind the camera; their measurements still match (x/z, y/z) exactly.
  for (int i = 0; i < 10; ++i) {
    const Eigen::Vector3d pc = s.T_c_w * s.obs[static_cast<std::size_t>(i)].p_w;
    s.obs[static_cast<std::size_t>(i)].p_w = T_w_c * (-pc);
  }
  const PoseOptimizationResult r = optimize_pose(perturb(s.T_c_w, 0.01, 0.02), s.obs, kFx, kFy);
  ASSERT_TRUE(r.ok);
  for (int i = 0; i < 10; ++i) EXPECT_EQ(r.inlier[static_cast<std::size_t>(i)], 0) << i;
  EXPECT_EQ(r.inliers, 90);
  EXPECT_LT(rotation_error(r.T_c_w, s.T_c_w), 1e-6);
}

TEST(PoseOptimizer, DegenerateInputIsNotOk) {
  const Scene s = make_scene(50, 0.0, 0.0, 4);
  const SE3d start = perturb(s.T_c_w, 0.02, 0.05);

  const std::vector<PoseObservation> two(s.obs.begin(), s.obs.begin() + 2);
  PoseOptimizationResult r = optimize_pose(start, two, kFx, kFy);
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.T_c_w.isApprox(start, 0.0));
  EXPECT_EQ(r.inlier.size(), 2u);

  r = optimize_pose(start, {}, kFx, kFy);
  EXPECT_FALSE(r.ok);

  SE3d nan_pose = start;
  nan_pose.translation().x() = std::numeric_limits<double>::quiet_NaN();
  r = optimize_pose(nan_pose, s.obs, kFx, kFy);
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.T_c_w.matrix().allFinite());

  std::vector<PoseObservation> nan_points = s.obs;
  for (auto& o : nan_points) o.p_w.y() = std::numeric_limits<double>::quiet_NaN();
  r = optimize_pose(start, nan_points, kFx, kFy);
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.T_c_w.matrix().allFinite());

  r = optimize_pose(start, s.obs, std::numeric_limits<double>::infinity(), kFy);
  EXPECT_FALSE(r.ok);
}

TEST(PoseOptimizer, SingleNonFiniteObservationIsAnOutlier) {
  Scene s = make_scene(50, 0.0, 0.0, 5);
  s.obs[3].xn.x() = std::numeric_limits<double>::quiet_NaN();
  s.obs[7].sigma = 0.0;
  const PoseOptimizationResult r = optimize_pose(perturb(s.T_c_w, 0.02, 0.05), s.obs, kFx, kFy);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.inlier[3], 0);
  EXPECT_EQ(r.inlier[7], 0);
  EXPECT_EQ(r.inliers, 48);
  EXPECT_TRUE(r.T_c_w.matrix().allFinite());
  EXPECT_LT(rotation_error(r.T_c_w, s.T_c_w), 1e-6);
}

TEST(PoseOptimizer, TooFewInliersIsNotOk) {
  Scene s = make_scene(8, 0.0, 0.0, 6);
  const PoseOptimizationResult r = optimize_pose(perturb(s.T_c_w, 0.01, 0.01), s.obs, kFx, kFy);
  EXPECT_FALSE(r.ok);  // 8 < min_inliers (10)
  EXPECT_EQ(r.inliers, 8);
}

TEST(PoseOptimizer, IsDeterministic) {
  const Scene s = make_scene(200, 0.2, 1.0, 8);
  const SE3d start = perturb(s.T_c_w, 0.04, 0.1);
  const PoseOptimizationResult a = optimize_pose(start, s.obs, kFx, kFy);
  const PoseOptimizationResult b = optimize_pose(start, s.obs, kFx, kFy);
  EXPECT_TRUE(a.T_c_w.matrix() == b.T_c_w.matrix());
  EXPECT_EQ(a.inlier, b.inlier);
  EXPECT_EQ(a.final_rms_px, b.final_rms_px);
}

}  // namespace
}  // namespace qdslam
