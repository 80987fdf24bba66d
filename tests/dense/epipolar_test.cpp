// Epipolar sampling in raw images (with and without distortion): the candidates follow the true
// projections of the ray, are 8-connected, span the depth range plus the band, and stay inside
// the image; the ray table matches the camera; triangulation recovers known points.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "core/dense/epipolar.hpp"
#include "dense/dense_test_scene.hpp"

namespace qdslam {
namespace {

struct PairSetup {
  PinholeCamera cam1, cam2;
  SE3d T21;
  std::shared_ptr<const RayTable> r1, r2;
};

PairSetup make(bool distorted) {
  CameraIntrinsics k = test::test_intrinsics(320, 240, 300.0);
  CameraIntrinsics k2 = k;
  if (distorted) k2.dist = {-0.2, 0.05, 0.001, 0.002, 0.0};
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(0.05, Eigen::Vector3d(0.2, 1.0, 0.1).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(-6.0, 0.8, -2.0);  // lateral with a forward component
  const PinholeCamera c1(k), c2(k2);
  return {c1, c2, T, std::make_shared<const RayTable>(c1), std::make_shared<const RayTable>(c2)};
}

class Epipolar : public ::testing::TestWithParam<bool> {};

TEST_P(Epipolar, CandidatesFollowTheProjectedRay) {
  const PairSetup s = make(GetParam());
  const PairGeometry g(s.cam1, s.cam2, s.T21, s.r1, s.r2);
  for (const cv::Point px : {cv::Point(160, 120), cv::Point(60, 50), cv::Point(250, 200)}) {
    const auto c = g.epipolar_candidates(px.x, px.y, 50.0, 200.0, 0.0, 9);
    ASSERT_GT(c.size(), 10u);
    for (std::size_t i = 1; i < c.size(); ++i) {
      EXPECT_LE(std::max(std::abs(c[i].x - c[i - 1].x), std::abs(c[i].y - c[i - 1].y)), 1) << i;
      EXPECT_NE(c[i], c[i - 1]);
    }
    for (const auto& q : c) {
      EXPECT_GE(q.x, 9);
      EXPECT_GE(q.y, 9);
      EXPECT_LT(q.x, 320 - 9);
      EXPECT_LT(q.y, 240 - 9);
    }
    // Every depth in range projects within 0.75 px of some candidate (rounding: <= 0.71).
    for (double z = 50.0; z <= 200.0; z *= 1.05) {
      const auto p = g.project_second(g.point_first(px.x, px.y, z));
      ASSERT_TRUE(p);
      if (!s.cam2.in_image(*p, 10)) continue;
      double best = 1e9;
      for (const auto& q : c) best = std::min(best, (Eigen::Vector2d(q.x, q.y) - *p).norm());
      EXPECT_LT(best, 0.75) << "z " << z;
    }
  }
}

TEST_P(Epipolar, BandExtendsBothEnds) {
  const PairSetup s = make(GetParam());
  const PairGeometry g(s.cam1, s.cam2, s.T21, s.r1, s.r2);
  const auto plain = g.epipolar_candidates(160, 120, 80.0, 120.0, 0.0, 0);
  const auto banded = g.epipolar_candidates(160, 120, 80.0, 120.0, 10.0, 0);
  ASSERT_FALSE(plain.empty());
  // 10 steps of 1 px at each end; a diagonal direction may round two steps to one pixel.
  EXPECT_GE(banded.size(), plain.size() + 12);
  EXPECT_LE(banded.size(), plain.size() + 20);
  const auto far = g.project_second(g.point_first(160, 120, 200.0));
  const auto near = g.project_second(g.point_first(160, 120, 80.0 * 0.9));
  ASSERT_TRUE(far && near);
  // The band lies on the line's continuation: a depth just beyond the range is covered.
  double best = 1e9;
  for (const auto& q : banded) best = std::min(best, (Eigen::Vector2d(q.x, q.y) - *near).norm());
  EXPECT_LT(best, 1.0);
}

TEST_P(Epipolar, TriangulationRecoversKnownPoints) {
  const PairSetup s = make(GetParam());
  const PairGeometry g(s.cam1, s.cam2, s.T21, s.r1, s.r2);
  for (const cv::Point px : {cv::Point(160, 120), cv::Point(40, 30), cv::Point(300, 220)}) {
    for (double z : {40.0, 100.0, 180.0}) {
      const auto p2 = g.project_second(g.point_first(px.x, px.y, z));
      ASSERT_TRUE(p2);
      const auto t = g.triangulate(px.x, px.y, *p2);
      ASSERT_TRUE(t);
      // Sub-pixel rays are interpolated in the ray table: exact for a pinhole, ~1e-3 px with distortion.
      EXPECT_NEAR(t->depth, z, 1e-4 * z);
      EXPECT_LT(t->reprojection_px, 2e-3);
      EXPECT_GT(t->parallax_deg, 0.5);
      // Off the epipolar line the reprojection error shows it.
      const Eigen::Vector2d off = *p2 + Eigen::Vector2d(0.0, 3.0);
      const auto bad = g.triangulate(px.x, px.y, off);
      if (bad) {
        EXPECT_GT(bad->reprojection_px, 1.0);
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Dense, Epipolar, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool>& p) { return p.param ? "Distorted" : "Pinhole"; });

TEST(RayTable, MatchesTheCameraAndInterpolates) {
  CameraIntrinsics k = test::test_intrinsics(64, 48, 60.0);
  k.dist = {-0.1, 0.01, 0.0, 0.0, 0.0};
  const PinholeCamera cam(k);
  const RayTable t(cam);
  EXPECT_TRUE(t.matches(k));
  CameraIntrinsics other = k;
  other.fx += 1.0;
  EXPECT_FALSE(t.matches(other));
  for (const Eigen::Vector2d& px : {Eigen::Vector2d(10.3, 20.7), Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(62.5, 46.9)}) {
    const auto a = t.normalized(px);
    const auto b = cam.unproject(px);
    ASSERT_TRUE(a && b);
    EXPECT_NEAR(a->x(), b->x(), 1e-4);
    EXPECT_NEAR(a->y(), b->y(), 1e-4);
  }
  EXPECT_FALSE(t.normalized(Eigen::Vector2d(-1.0, 5.0)));
  EXPECT_FALSE(t.normalized(Eigen::Vector2d(5.0, 48.0)));
}

TEST(PairGeometry, RejectsRayTablesOfAnotherCamera) {
  const PairSetup s = make(false);
  EXPECT_THROW(PairGeometry(s.cam1, s.cam2, s.T21, s.r1, std::make_shared<const RayTable>(
                                                              PinholeCamera(test::test_intrinsics(100, 80, 90.0)))),
               InputError);
}

}  // namespace
}  // namespace qdslam
