// Two-view initialisation on synthetic correspondences with known motion and structure.
#include <gtest/gtest.h>

#include <random>

#include "core/tracking/initializer.hpp"

namespace qdslam {
namespace {

constexpr double kF = 500.0;

struct Views {
  std::vector<Eigen::Vector2d> ref, cur;
  std::vector<double> sigma;
};

// Points in the reference camera; planar = all on the plane z = 100 + 0.2 x.
Views make_views(const SE3d& T_cur_ref, bool planar, double noise_px, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(-50, 50), uz(60, 160);
  std::normal_distribution<double> noise(0.0, noise_px / kF);
  Views v;
  while (static_cast<int>(v.ref.size()) < n) {
    Eigen::Vector3d p(ux(rng), ux(rng) * 0.75, 0);
    p.z() = planar ? 100.0 + 0.2 * p.x() : uz(rng);
    const Eigen::Vector3d q = T_cur_ref * p;
    if (q.z() <= 0) continue;
    const Eigen::Vector2d a = p.head<2>() / p.z(), b = q.head<2>() / q.z();
    if (std::abs(a.x()) > 0.64 || std::abs(b.x()) > 0.64 || std::abs(a.y()) > 0.48 || std::abs(b.y()) > 0.48) continue;
    v.ref.push_back(a + Eigen::Vector2d(noise(rng), noise(rng)));
    v.cur.push_back(b + Eigen::Vector2d(noise(rng), noise(rng)));
    v.sigma.push_back(1.0);
  }
  return v;
}

SE3d motion(double tx, double ty, double tz, double yaw_deg) {
  SE3d T_ref_cur = SE3d::Identity();  // camera moves by (tx, ty, tz) in the reference frame
  T_ref_cur.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
  T_ref_cur.translation() = Eigen::Vector3d(tx, ty, tz);
  return T_ref_cur.inverse();
}

void expect_motion(const TwoViewResult& r, const SE3d& truth) {
  ASSERT_TRUE(r.ok) << r.reason << " (H ratio " << r.homography_ratio << ")";
  const Eigen::Matrix3d dR = r.T_cur_ref.linear() * truth.linear().transpose();
  EXPECT_LT(Eigen::AngleAxisd(dR).angle() * 180 / M_PI, 0.5);
  const double cosang = r.T_cur_ref.translation().normalized().dot(truth.translation().normalized());
  EXPECT_GT(cosang, 0.995);
}

TEST(Initializer, GeneralSceneUsesTheFundamentalMatrix) {
  const SE3d T = motion(12, 2, 3, -4);
  const Views v = make_views(T, false, 0.5, 400, 1);
  const TwoViewResult r = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  expect_motion(r, T);
  EXPECT_FALSE(r.used_homography) << r.homography_ratio;
  EXPECT_GT(r.num_good, 300);
  // Points are up to scale: with |t| = 1 their depth is true depth / |t_true|.
  const double scale = T.translation().norm();
  int checked = 0;
  for (size_t i = 0; i < v.ref.size() && checked < 20; ++i) {
    if (!r.good[i]) continue;
    const Eigen::Vector3d p = r.points_ref[i] * scale;
    EXPECT_GT(p.z(), 55);
    EXPECT_LT(p.z(), 165);
    ++checked;
  }
}

TEST(Initializer, PlanarSceneUsesTheHomography) {
  const SE3d T = motion(10, -3, 2, 3);
  const Views v = make_views(T, true, 0.5, 400, 2);
  const TwoViewResult r = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  expect_motion(r, T);
  EXPECT_TRUE(r.used_homography) << r.homography_ratio;
}

TEST(Initializer, TinyBaselineWaitsForParallax) {
  const SE3d T = motion(0.5, 0, 0, 0);
  const Views v = make_views(T, false, 0.3, 400, 3);
  const TwoViewResult r = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  EXPECT_FALSE(r.ok);
  EXPECT_FALSE(r.reason.empty());
}

TEST(Initializer, TooFewMatchesSaysSo) {
  const Views v = make_views(motion(10, 0, 0, 0), false, 0.3, 50, 4);
  const TwoViewResult r = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.reason.find("too few matches"), std::string::npos) << r.reason;
}

TEST(Initializer, OutliersDoNotBreakIt) {
  const SE3d T = motion(-10, 4, 5, 5);
  Views v = make_views(T, false, 0.5, 400, 5);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-0.6, 0.6);
  for (size_t i = 0; i < v.cur.size(); i += 4) v.cur[i] = Eigen::Vector2d(u(rng), u(rng) * 0.75);  // 25% wrong
  const TwoViewResult r = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  expect_motion(r, T);
}

TEST(Initializer, DeterministicOnRepeat) {
  const Views v = make_views(motion(8, 1, 2, 2), false, 1.0, 300, 6);
  const TwoViewResult a = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  const TwoViewResult b = initialize_two_view(v.ref, v.cur, v.sigma, kF, kF, TrackingConfig{});
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.T_cur_ref.matrix(), b.T_cur_ref.matrix());
  EXPECT_EQ(a.good, b.good);
}

}  // namespace
}  // namespace qdslam
