// PinholeCamera: round trips over the image, analytic vs numerical Jacobians, invalid input.
#include "core/geometry/camera.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "geometry/distortion_cases.hpp"

namespace qdslam {
namespace {

using testing::distortion_cases;
using testing::DistortionCase;
using testing::laparoscope;


class CameraDistortion : public ::testing::TestWithParam<DistortionCase> {};

TEST_P(CameraDistortion, UnprojectThenProjectOverWholeImage) {
  const PinholeCamera cam(laparoscope(GetParam().dist));
  double worst = 0.0;
  int n = 0;
  for (double v = -0.5; v <= cam.height() - 0.5; v += 479.0 / 24.0) {
    for (double u = -0.5; u <= cam.width() - 0.5; u += 639.0 / 32.0) {
      const Eigen::Vector2d px(u, v);
      const auto ray = cam.unproject(px);
      ASSERT_TRUE(ray.has_value()) << "unproject failed at " << px.transpose();
      EXPECT_DOUBLE_EQ(ray->z(), 1.0);
      for (double depth : {0.01, 1.0, 250.0}) {
        const auto back = cam.project(*ray * depth);
        ASSERT_TRUE(back.has_value());
        worst = std::max(worst, (*back - px).norm());
        ++n;
      }
    }
  }
  EXPECT_GT(n, 500);
  EXPECT_LT(worst, 1e-9) << GetParam().name;
}

TEST_P(CameraDistortion, ProjectThenUnprojectRecoversRay) {
  const PinholeCamera cam(laparoscope(GetParam().dist));
  int inside = 0;
  for (double y = -0.7; y <= 0.7; y += 0.05) {
    for (double x = -0.9; x <= 0.9; x += 0.05) {
      const Eigen::Vector3d p(x * 3.0, y * 3.0, 3.0);
      const auto px = cam.project(p);
      ASSERT_TRUE(px.has_value());
      if (!cam.in_image(*px)) continue;
      ++inside;
      const auto ray = cam.unproject(*px);
      ASSERT_TRUE(ray.has_value()) << "at " << p.transpose();
      EXPECT_NEAR(ray->x(), x, 1e-11);
      EXPECT_NEAR(ray->y(), y, 1e-11);
    }
  }
  EXPECT_GT(inside, 300) << GetParam().name;
}

TEST_P(CameraDistortion, DistortJacobianMatchesCentralDifferences) {
  const PinholeCamera cam(laparoscope(GetParam().dist));
  const double h = 1e-6;
  for (double y = -0.8; y <= 0.8; y += 0.2) {
    for (double x = -1.0; x <= 1.0; x += 0.2) {
      const Eigen::Vector2d xn(x + 0.013, y - 0.007);
      const Eigen::Matrix2d analytic = cam.distort_jacobian(xn);
      Eigen::Matrix2d numeric;
      for (int c = 0; c < 2; ++c) {
        Eigen::Vector2d d = Eigen::Vector2d::Zero();
        d[c] = h;
        numeric.col(c) = (cam.distort(xn + d) - cam.distort(xn - d)) / (2.0 * h);
      }
      EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), 1e-8) << "at " << xn.transpose();
    }
  }
}

TEST_P(CameraDistortion, ProjectJacobianMatchesCentralDifferences) {
  const PinholeCamera cam(laparoscope(GetParam().dist));
  const std::vector<Eigen::Vector3d> points = {
      {0.0, 0.0, 1.0}, {0.3, -0.2, 0.8}, {-1.1, 0.7, 2.5}, {4.0, 3.1, 6.0}, {-0.05, 0.02, 0.05}};
  for (const auto& p : points) {
    const Eigen::Matrix<double, 2, 3> analytic = cam.project_jacobian(p);
    const double h = 1e-6 * p.z();
    Eigen::Matrix<double, 2, 3> numeric;
    for (int c = 0; c < 3; ++c) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d[c] = h;
      numeric.col(c) = (*cam.project(p + d) - *cam.project(p - d)) / (2.0 * h);
    }
    const double scale = analytic.cwiseAbs().maxCoeff();
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), 1e-7 * scale) << "at " << p.transpose();
  }
}

INSTANTIATE_TEST_SUITE_P(Sets, CameraDistortion, ::testing::ValuesIn(distortion_cases()),
                         [](const auto& test_info) { return test_info.param.name; });

TEST(Camera, ProjectsPrincipalPointAndKnownPixel) {
  const PinholeCamera cam(laparoscope({0, 0, 0, 0, 0}));
  const auto c = cam.project({0.0, 0.0, 2.0});
  ASSERT_TRUE(c.has_value());
  EXPECT_DOUBLE_EQ(c->x(), 321.7);
  EXPECT_DOUBLE_EQ(c->y(), 238.2);
  const auto p = cam.project({1.0, -0.5, 2.0});
  ASSERT_TRUE(p.has_value());
  EXPECT_DOUBLE_EQ(p->x(), 321.7 + 420.0 * 0.5);
  EXPECT_DOUBLE_EQ(p->y(), 238.2 - 418.5 * 0.25);
  const Eigen::Matrix3d k = cam.camera_matrix();
  EXPECT_EQ(k(0, 0), 420.0);
  EXPECT_EQ(k(1, 2), 238.2);
  EXPECT_EQ(k(2, 2), 1.0);
  EXPECT_EQ(k(0, 1), 0.0);
}

TEST(Camera, DistortionMatchesHandComputedFormula) {
  const PinholeCamera cam(laparoscope({-0.35, 0.15, 0.002, -0.001, 0.03}));
  const double x = 0.4, y = -0.3;
  const double r2 = x * x + y * y;
  const double radial = 1 - 0.35 * r2 + 0.15 * r2 * r2 + 0.03 * r2 * r2 * r2;
  const Eigen::Vector2d d = cam.distort({x, y});
  EXPECT_NEAR(d.x(), x * radial + 2 * 0.002 * x * y - 0.001 * (r2 + 2 * x * x), 1e-15);
  EXPECT_NEAR(d.y(), y * radial + 0.002 * (r2 + 2 * y * y) + 2 * -0.001 * x * y, 1e-15);
}

TEST(Camera, PointsOnOrBehindTheCameraAreRejected) {
  const PinholeCamera cam(laparoscope({-0.35, 0.15, 0, 0, 0}));
  EXPECT_FALSE(cam.project({0.1, 0.2, 0.0}).has_value());
  EXPECT_FALSE(cam.project({0.1, 0.2, -1.0}).has_value());
  EXPECT_FALSE(cam.project({0.0, 0.0, -1e-12}).has_value());
  EXPECT_FALSE(cam.project({0.0, 0.0, std::numeric_limits<double>::quiet_NaN()}).has_value());
  EXPECT_TRUE(cam.project({0.0, 0.0, 1e-9}).has_value());
}

TEST(Camera, UndistortFailsBeyondTheFoldOfTheLens) {
  // r_d = r (1 - 0.35 r^2) peaks at r_d ~ 0.65: larger distorted radii have no physical preimage.
  const PinholeCamera cam(laparoscope({-0.35, 0, 0, 0, 0}));
  EXPECT_TRUE(cam.undistort({0.6, 0.0}).has_value());
  EXPECT_FALSE(cam.undistort({0.7, 0.0}).has_value());
  EXPECT_FALSE(cam.undistort({0.0, -2.0}).has_value());
  EXPECT_FALSE(cam.unproject({321.7 + 420.0 * 0.8, 238.2}).has_value());
  EXPECT_FALSE(cam.undistort({std::numeric_limits<double>::quiet_NaN(), 0.0}).has_value());
  // Far outside, Newton can converge to a root flipped through the centre (radial factor < 0):
  // a solution of the polynomial, but no ray reaches the pixel from there.
  EXPECT_FALSE(cam.undistort({-2.95, -3.0}).has_value());
  int solved = 0;
  for (double y = -3.0; y <= 3.0; y += 0.1) {
    for (double x = -3.0; x <= 3.0; x += 0.1) {
      const Eigen::Vector2d xd(x, y);
      const auto xn = cam.undistort(xd);
      if (!xn) continue;
      ++solved;
      EXPECT_LT((cam.distort(*xn) - xd).norm(), 1e-10);
      EXPECT_GT(xn->dot(xd), 0.0) << "flipped solution for " << xd.transpose();
      EXPECT_GT(cam.distort_jacobian(*xn).determinant(), 0.0) << "folded solution for " << xd.transpose();
    }
  }
  EXPECT_GT(solved, 100);
}

TEST(Camera, InImageUsesPixelCentresAndBorder) {
  const PinholeCamera cam(laparoscope({0, 0, 0, 0, 0}));
  EXPECT_TRUE(cam.in_image({0.0, 0.0}));
  EXPECT_TRUE(cam.in_image({-0.5, -0.5}));
  EXPECT_FALSE(cam.in_image({-0.51, 10.0}));
  EXPECT_TRUE(cam.in_image({639.49, 479.49}));
  EXPECT_FALSE(cam.in_image({639.5, 100.0}));
  EXPECT_FALSE(cam.in_image({100.0, 479.5}));
  EXPECT_FALSE(cam.in_image({5.0, 100.0}, 9.0));
  EXPECT_TRUE(cam.in_image({9.0, 100.0}, 9.0));
  EXPECT_TRUE(cam.in_image({630.0, 470.0}, 9.0));
  EXPECT_FALSE(cam.in_image({631.0, 470.0}, 9.0));
}

// A resized camera projects every point where cv::resize puts its pixel: (x + 0.5) s - 0.5.
TEST(Camera, ResizedCameraFollowsTheResizedImage) {
  const PinholeCamera cam(laparoscope({-0.3, 0.1, 0.001, -0.002, 0.0}));
  const PinholeCamera half = cam.resized(cam.width() / 2, cam.height() / 3);
  EXPECT_EQ(half.width(), cam.width() / 2);
  EXPECT_EQ(half.height(), cam.height() / 3);
  const double sx = 0.5, sy = static_cast<double>(cam.height() / 3) / cam.height();
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(0.4, -0.3, 1.5),
                                  Eigen::Vector3d(-0.5, 0.2, 1.0)}) {
    const auto a = cam.project(p), b = half.project(p);
    ASSERT_TRUE(a && b);
    EXPECT_NEAR(b->x(), (a->x() + 0.5) * sx - 0.5, 1e-9);
    EXPECT_NEAR(b->y(), (a->y() + 0.5) * sy - 0.5, 1e-9);
  }
  EXPECT_THROW(cam.resized(0, 10), InputError);
}

// A pyramid level's camera projects every point where cv::pyrDown puts its pixel: pixel x' of a
// level is centred on pixel 2x' of the level below, so x' = x / 2^level; the size is halved
// rounding up, as cv::pyrDown's default.
TEST(Camera, PyramidLevelCameraFollowsPyrDown) {
  const PinholeCamera cam(laparoscope({-0.3, 0.1, 0.001, -0.002, 0.0}));
  EXPECT_EQ(cam.pyramid_level(0).intrinsics().fx, cam.intrinsics().fx);
  for (int level : {1, 2}) {
    const PinholeCamera l = cam.pyramid_level(level);
    cv::Mat img(cam.height(), cam.width(), CV_8UC1, cv::Scalar(0)), down = img;
    for (int i = 0; i < level; ++i) cv::pyrDown(down, down);
    EXPECT_EQ(l.width(), down.cols);
    EXPECT_EQ(l.height(), down.rows);
    const double f = 1 << level;
    for (const Eigen::Vector3d& p :
         {Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(0.4, -0.3, 1.5), Eigen::Vector3d(-0.5, 0.2, 1.0)}) {
      const auto a = cam.project(p), b = l.project(p);
      ASSERT_TRUE(a && b);
      EXPECT_NEAR(b->x(), a->x() / f, 1e-9);
      EXPECT_NEAR(b->y(), a->y() / f, 1e-9);
    }
  }
  // An odd size rounds up, as cv::pyrDown does.
  CameraIntrinsics k = cam.intrinsics();
  k.width = 641;
  k.height = 481;
  EXPECT_EQ(PinholeCamera(k).pyramid_level(1).width(), 321);
  EXPECT_EQ(PinholeCamera(k).pyramid_level(1).height(), 241);
  EXPECT_THROW(cam.pyramid_level(-1), InputError);
}

TEST(Camera, HasDistortion) {
  EXPECT_FALSE(laparoscope({0, 0, 0, 0, 0}).has_distortion());
  EXPECT_TRUE(laparoscope({0, 0, 0, 0, 1e-9}).has_distortion());
  EXPECT_TRUE(laparoscope({0, 0, -0.001, 0, 0}).has_distortion());
}

void expect_rejected(CameraIntrinsics k, const std::string& needle) {
  try {
    const PinholeCamera cam(k);
    ADD_FAILURE() << "accepted invalid intrinsics; expected an error about " << needle;
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr(needle));
  }
}

TEST(Camera, InvalidIntrinsicsAreRejectedNamingTheValue) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  auto k = laparoscope({0, 0, 0, 0, 0});
  auto bad = k;
  bad.width = 0;
  expect_rejected(bad, "width = 0");
  bad = k;
  bad.height = -3;
  expect_rejected(bad, "height = -3");
  bad = k;
  bad.fx = 0.0;
  expect_rejected(bad, "fx = 0");
  bad = k;
  bad.fy = -400.0;
  expect_rejected(bad, "fy = -400");
  bad = k;
  bad.fx = inf;
  expect_rejected(bad, "fx = inf");
  bad = k;
  bad.cx = nan;
  expect_rejected(bad, "cx = nan");
  bad = k;
  bad.cy = -inf;
  expect_rejected(bad, "cy = -inf");
  bad = k;
  bad.dist[0] = nan;
  expect_rejected(bad, "k1 = nan");
  bad = k;
  bad.dist[3] = inf;
  expect_rejected(bad, "p2 = inf");
  bad = k;
  bad.dist[4] = nan;
  expect_rejected(bad, "k3 = nan");
  EXPECT_NO_THROW(PinholeCamera{k});
}

}  // namespace
}  // namespace qdslam
