// Intrinsics and distortion of the synthetic laparoscope.
#include "tools/synth/camera_model.hpp"

#include <Eigen/LU>

#include <cmath>
#include <numbers>

namespace qdslam::synth {

CameraIntrinsics make_intrinsics(int width, int height, double hfov_deg, const Distortion& dist) {
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  k.fx = 0.5 * width / std::tan(0.5 * hfov_deg * std::numbers::pi / 180.0);
  k.fy = k.fx;
  k.cx = 0.5 * (width - 1) + 1.25 * width / 640.0;
  k.cy = 0.5 * (height - 1) - 0.85 * height / 480.0;
  k.dist = dist;
  return k;
}

Eigen::Vector2d distort_normalized(const Distortion& k, const Eigen::Vector2d& xn) {
  const double x = xn.x(), y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
  return {x * radial + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x),
          y * radial + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y};
}

Eigen::Matrix2d distort_normalized_jacobian(const Distortion& k, const Eigen::Vector2d& xn) {
  const double x = xn.x(), y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
  const double dr = k[0] + 2.0 * k[1] * r2 + 3.0 * k[4] * r2 * r2;  // d radial / d r2
  Eigen::Matrix2d J;
  J(0, 0) = radial + 2.0 * x * x * dr + 2.0 * k[2] * y + 6.0 * k[3] * x;
  J(0, 1) = 2.0 * x * y * dr + 2.0 * k[2] * x + 2.0 * k[3] * y;
  J(1, 0) = 2.0 * x * y * dr + 2.0 * k[2] * x + 2.0 * k[3] * y;
  J(1, 1) = radial + 2.0 * y * y * dr + 6.0 * k[2] * y + 2.0 * k[3] * x;
  return J;
}

std::optional<Eigen::Vector2d> undistort_normalized(const Distortion& k, const Eigen::Vector2d& xd) {
  Eigen::Vector2d x = xd;
  for (int it = 0; it < 60; ++it) {
    const Eigen::Vector2d r = distort_normalized(k, x) - xd;
    if (r.squaredNorm() < 1e-28) break;
    const Eigen::Matrix2d J = distort_normalized_jacobian(k, x);
    const double det = J.determinant();
    if (!(std::abs(det) > 1e-12)) return std::nullopt;
    x -= J.inverse() * r;
    if (!x.allFinite() || x.squaredNorm() > 1e6) return std::nullopt;
  }
  if ((distort_normalized(k, x) - xd).norm() > 1e-11) return std::nullopt;
  if (distort_normalized_jacobian(k, x).determinant() <= 0.0) return std::nullopt;
  return x;
}

std::optional<Eigen::Vector2d> project_point(const CameraIntrinsics& k, const Eigen::Vector3d& p_c) {
  if (!(p_c.z() > 0.0)) return std::nullopt;
  const Eigen::Vector2d xd = distort_normalized(k.dist, {p_c.x() / p_c.z(), p_c.y() / p_c.z()});
  return Eigen::Vector2d(k.fx * xd.x() + k.cx, k.fy * xd.y() + k.cy);
}

}  // namespace qdslam::synth
