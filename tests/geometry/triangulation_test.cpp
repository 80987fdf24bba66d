// Triangulation with known geometry.
#include <gtest/gtest.h>

#include "core/geometry/triangulation.hpp"

namespace qdslam {
namespace {

SE3d camera_at(const Eigen::Vector3d& c, double yaw) {
  SE3d T_w_c = SE3d::Identity();
  T_w_c.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix();
  T_w_c.translation() = c;
  return T_w_c;
}

Eigen::Vector2d observe(const SE3d& T_c_w, const Eigen::Vector3d& p) {
  const Eigen::Vector3d q = T_c_w * p;
  return q.head<2>() / q.z();
}

TEST(Triangulation, RecoversAKnownPoint) {
  const SE3d Ta = camera_at({0, 0, 0}, 0.0).inverse(), Tb = camera_at({10, 1, -2}, -0.1).inverse();
  const Eigen::Vector3d p(3, -2, 70);
  const auto x = triangulate_dlt(Ta, Tb, observe(Ta, p), observe(Tb, p));
  ASSERT_TRUE(x.has_value());
  EXPECT_LT((*x - p).norm(), 1e-9);
  EXPECT_LT(reprojection_error2(Ta, *x, observe(Ta, p), 500, 500), 1e-12);
}

TEST(Triangulation, ParallelRaysHaveNoFiniteSolution) {
  const SE3d Ta = camera_at({0, 0, 0}, 0.0).inverse(), Tb = camera_at({10, 0, 0}, 0.0).inverse();
  const Eigen::Vector2d x(0.1, 0.0);  // same direction from both: the point is at infinity
  EXPECT_FALSE(triangulate_dlt(Ta, Tb, x, x).has_value());
}

TEST(Triangulation, ParallaxAndBehindCamera) {
  EXPECT_NEAR(parallax_angle({0, 0, 10}, {-10, 0, 0}, {10, 0, 0}), M_PI / 2, 1e-12);
  EXPECT_TRUE(std::isinf(reprojection_error2(SE3d::Identity(), {0, 0, -5}, {0, 0}, 500, 500)));
}

}  // namespace
}  // namespace qdslam
