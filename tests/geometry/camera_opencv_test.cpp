// PinholeCamera against OpenCV's reference implementation (cv::projectPoints, cv::undistortPoints):
// our model must be OpenCV's exact plumb_bob model, so calibrations from OpenCV apply unchanged.
#include <gtest/gtest.h>

// The OpenCV headers are on the include path only when the test links OpenCV (calib3d).
#if __has_include(<opencv2/calib3d.hpp>)

#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <vector>

#include "core/geometry/camera.hpp"
#include "geometry/distortion_cases.hpp"

namespace qdslam {
namespace {

using testing::laparoscope;

cv::Mat camera_matrix(const CameraIntrinsics& k) {
  return (cv::Mat_<double>(3, 3) << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1);
}

cv::Mat dist_coeffs(const CameraIntrinsics& k) {
  return (cv::Mat_<double>(1, 5) << k.dist[0], k.dist[1], k.dist[2], k.dist[3], k.dist[4]);
}

TEST(CameraOpenCv, ProjectAndJacobianMatchProjectPoints) {
  for (const auto& c : testing::distortion_cases()) {
    const CameraIntrinsics k = laparoscope(c.dist);
    const PinholeCamera cam(k);
    std::vector<cv::Point3d> object;
    for (double y = -0.75; y <= 0.75; y += 0.1) {
      for (double x = -1.0; x <= 1.0; x += 0.1) object.emplace_back(x * 2.0, y * 2.0, 2.0 + 0.3 * x);
    }
    std::vector<cv::Point2d> image;
    cv::Mat jac;
    cv::projectPoints(object, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), camera_matrix(k), dist_coeffs(k), image, jac);
    ASSERT_EQ(image.size(), object.size());
    for (size_t i = 0; i < object.size(); ++i) {
      const Eigen::Vector3d p(object[i].x, object[i].y, object[i].z);
      const auto px = cam.project(p);
      ASSERT_TRUE(px.has_value());
      EXPECT_NEAR(px->x(), image[i].x, 1e-6) << c.name << " point " << p.transpose();
      EXPECT_NEAR(px->y(), image[i].y, 1e-6) << c.name << " point " << p.transpose();
      // With rvec = 0, d pixel / d tvec (columns 3..5 of OpenCV's Jacobian) is d pixel / d p_c.
      const Eigen::Matrix<double, 2, 3> j = cam.project_jacobian(p);
      for (int r = 0; r < 2; ++r) {
        for (int col = 0; col < 3; ++col) {
          EXPECT_NEAR(j(r, col), jac.at<double>(static_cast<int>(2 * i) + r, 3 + col),
                      1e-6 * std::abs(j(r, col)) + 1e-9)
              << c.name << " point " << p.transpose();
        }
      }
    }
  }
}

TEST(CameraOpenCv, UnprojectMatchesUndistortPoints) {
  for (const auto& c : testing::distortion_cases()) {
    const CameraIntrinsics k = laparoscope(c.dist);
    const PinholeCamera cam(k);
    std::vector<cv::Point2d> pixels;
    for (double v = 0.0; v <= 479.0; v += 479.0 / 16.0) {
      for (double u = 0.0; u <= 639.0; u += 639.0 / 20.0) pixels.emplace_back(u, v);
    }
    std::vector<cv::Point2d> normalised;
    // OpenCV's default stops after 5 fixed-point iterations; ask it for its converged answer.
    cv::undistortPoints(pixels, normalised, camera_matrix(k), dist_coeffs(k), cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 1000, 1e-11));
    ASSERT_EQ(normalised.size(), pixels.size());
    for (size_t i = 0; i < pixels.size(); ++i) {
      const auto ray = cam.unproject({pixels[i].x, pixels[i].y});
      ASSERT_TRUE(ray.has_value()) << c.name << " pixel " << pixels[i];
      // Compare in pixel units of the undistorted image.
      EXPECT_NEAR(ray->x() * k.fx, normalised[i].x * k.fx, 1e-6) << c.name << " pixel " << pixels[i];
      EXPECT_NEAR(ray->y() * k.fy, normalised[i].y * k.fy, 1e-6) << c.name << " pixel " << pixels[i];
    }
  }
}

}  // namespace
}  // namespace qdslam

#else

TEST(CameraOpenCv, ReferenceImplementationIsLinked) {
  FAIL() << "qdslam_geometry_tests must link opencv_calib3d (tests/CMakeLists.txt: "
            "qdslam_test(geometry LIBS qdslam::geometry opencv_calib3d)) to compare PinholeCamera with "
            "cv::projectPoints / cv::undistortPoints";
}

#endif
