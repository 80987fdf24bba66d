// Small SO(3) helpers shared by pose optimisation, bundle adjustment and epipolar geometry.
#pragma once

#include <Eigen/Core>
#include <cmath>

namespace qdslam {

// Below this angle the closed forms lose digits to cancellation; their Taylor series are exact to
// double precision there.
inline constexpr double kSo3SmallAngle = 1e-4;

// The cross-product matrix: skew(a) * b = a x b.
inline Eigen::Matrix3d skew(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

// Coefficients of the Rodrigues series: exp(W) = I + a W + b W^2, and c for the SE(3) V matrix /
// the SO(3) right Jacobian (c = (t - sin t) / t^3).
struct So3Coefficients {
  double a, b, c;
};
inline So3Coefficients so3_coefficients(const Eigen::Vector3d& w) {
  const double t2 = w.squaredNorm(), t = std::sqrt(t2);
  if (t < kSo3SmallAngle) return {1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0};
  return {std::sin(t) / t, (1.0 - std::cos(t)) / t2, (t - std::sin(t)) / (t2 * t)};
}

// Rotation matrix of the rotation vector w (angle |w| about w / |w|).
inline Eigen::Matrix3d so3_exp(const Eigen::Vector3d& w) {
  const So3Coefficients k = so3_coefficients(w);
  const Eigen::Matrix3d W = skew(w);
  return Eigen::Matrix3d::Identity() + k.a * W + k.b * (W * W);
}

}  // namespace qdslam
