// Pinhole camera with OpenCV's radial-tangential distortion: projection, its analytic Jacobians
// and the iterative inverse of the distortion.
#include "core/geometry/camera.hpp"

#include <Eigen/LU>
#include <charconv>
#include <cmath>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

// Newton's method on the 2x2 distortion map converges quadratically, so a few iterations
// reach machine precision; the cap only bounds pathological inputs.
constexpr int kMaxUndistortIterations = 50;
// Residual (normalised image units) below which iteration stops early.
constexpr double kUndistortStopResidual = 1e-15;
// Residual accepted as converged: 1e-11 in normalised units is < 1e-7 px for focal lengths
// below 10^4 px.
constexpr double kUndistortAcceptResidual = 1e-11;
// Smallest step-length factor tried by the backtracking line search.
constexpr double kMinStepFactor = 1.0 / 1024.0;

// Shortest text that reads back as the same double.
std::string show(double v) {
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, res.ptr);
}

void require_positive_finite(const char* name, double v) {
  if (!std::isfinite(v) || v <= 0.0) {
    throw InputError(std::string("PinholeCamera: ") + name + " = " + show(v) + " must be positive and finite");
  }
}

void require_finite(const char* name, double v) {
  if (!std::isfinite(v)) {
    throw InputError(std::string("PinholeCamera: ") + name + " = " + show(v) + " must be finite");
  }
}

}  // namespace

bool CameraIntrinsics::has_distortion() const {
  for (double d : dist) {
    if (d != 0.0) return true;
  }
  return false;
}

PinholeCamera::PinholeCamera(const CameraIntrinsics& k) : k_(k) {
  if (k.width <= 0) throw InputError("PinholeCamera: width = " + std::to_string(k.width) + " must be positive");
  if (k.height <= 0) throw InputError("PinholeCamera: height = " + std::to_string(k.height) + " must be positive");
  require_positive_finite("fx", k.fx);
  require_positive_finite("fy", k.fy);
  require_finite("cx", k.cx);
  require_finite("cy", k.cy);
  static constexpr const char* kDistNames[5] = {"k1", "k2", "p1", "p2", "k3"};
  for (size_t i = 0; i < k.dist.size(); ++i) require_finite(kDistNames[i], k.dist[i]);
}

Eigen::Matrix3d PinholeCamera::camera_matrix() const {
  Eigen::Matrix3d k;
  k << k_.fx, 0.0, k_.cx, 0.0, k_.fy, k_.cy, 0.0, 0.0, 1.0;
  return k;
}

Eigen::Vector2d PinholeCamera::distort(const Eigen::Vector2d& xn) const {
  const auto& [k1, k2, p1, p2, k3] = k_.dist;
  const double x = xn.x();
  const double y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double xy2 = 2.0 * x * y;
  return {x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2};
}

Eigen::Matrix2d PinholeCamera::distort_jacobian(const Eigen::Vector2d& xn) const {
  const auto& [k1, k2, p1, p2, k3] = k_.dist;
  const double x = xn.x();
  const double y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  // d radial / d r2; d r2 / dx = 2x.
  const double dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
  const double cross = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
  Eigen::Matrix2d j;
  j(0, 0) = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x;
  j(0, 1) = cross;
  j(1, 0) = cross;
  j(1, 1) = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x;
  return j;
}

std::optional<Eigen::Vector2d> PinholeCamera::undistort(const Eigen::Vector2d& xd) const {
  if (!xd.allFinite()) return std::nullopt;
  if (!k_.has_distortion()) return xd;
  Eigen::Vector2d x = xd;
  Eigen::Vector2d residual = distort(x) - xd;
  double err = residual.norm();
  for (int it = 0; it < kMaxUndistortIterations && err > kUndistortStopResidual; ++it) {
    const Eigen::Matrix2d j = distort_jacobian(x);
    const double det = j.determinant();
    if (!std::isfinite(det) || std::abs(det) < 1e-12) return std::nullopt;
    const Eigen::Vector2d step = j.inverse() * residual;
    // Backtracking keeps Newton from jumping across the fold of a strongly distorting lens.
    double t = 1.0;
    Eigen::Vector2d candidate = x - step;
    Eigen::Vector2d cand_residual = distort(candidate) - xd;
    while (!(cand_residual.norm() < err) && t > kMinStepFactor) {
      t *= 0.5;
      candidate = x - t * step;
      cand_residual = distort(candidate) - xd;
    }
    if (!(cand_residual.norm() < err)) break;  // no descent possible: stalled
    x = candidate;
    residual = cand_residual;
    err = residual.norm();
  }
  if (!(err <= kUndistortAcceptResidual)) return std::nullopt;
  // A solution where the map folds over (det <= 0, or the radial factor flips the point through
  // the centre) is the wrong preimage: no ray through the lens reaches that pixel from there.
  const double r2 = x.squaredNorm();
  const auto& [k1, k2, p1, p2, k3] = k_.dist;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  if (radial <= 0.0 || distort_jacobian(x).determinant() <= 0.0) return std::nullopt;
  return x;
}

std::optional<Eigen::Vector2d> PinholeCamera::project(const Eigen::Vector3d& p_c) const {
  if (!(p_c.z() > 0.0) || !p_c.allFinite()) return std::nullopt;
  const Eigen::Vector2d xd = distort(Eigen::Vector2d(p_c.x() / p_c.z(), p_c.y() / p_c.z()));
  return Eigen::Vector2d(k_.fx * xd.x() + k_.cx, k_.fy * xd.y() + k_.cy);
}

Eigen::Matrix<double, 2, 3> PinholeCamera::project_jacobian(const Eigen::Vector3d& p_c) const {
  const double iz = 1.0 / p_c.z();
  const Eigen::Vector2d xn(p_c.x() * iz, p_c.y() * iz);
  Eigen::Matrix<double, 2, 3> dxn_dp;
  dxn_dp << iz, 0.0, -xn.x() * iz, 0.0, iz, -xn.y() * iz;
  Eigen::Matrix<double, 2, 3> j = distort_jacobian(xn) * dxn_dp;
  j.row(0) *= k_.fx;
  j.row(1) *= k_.fy;
  return j;
}

std::optional<Eigen::Vector3d> PinholeCamera::unproject(const Eigen::Vector2d& px) const {
  const Eigen::Vector2d xd((px.x() - k_.cx) / k_.fx, (px.y() - k_.cy) / k_.fy);
  const auto xn = undistort(xd);
  if (!xn) return std::nullopt;
  return Eigen::Vector3d(xn->x(), xn->y(), 1.0);
}

bool PinholeCamera::in_image(const Eigen::Vector2d& px, double border) const {
  // Pixel i covers [i - 0.5, i + 0.5): a point is in the image when it rounds to a pixel at least
  // `border` pixels away from the edge.
  return px.x() >= border - 0.5 && px.y() >= border - 0.5 && px.x() < k_.width - 0.5 - border &&
         px.y() < k_.height - 0.5 - border;
}

PinholeCamera PinholeCamera::resized(int width, int height) const {
  if (width <= 0 || height <= 0)
    throw InputError("PinholeCamera::resized: size " + std::to_string(width) + "x" + std::to_string(height) +
                     " must be positive");
  const double sx = static_cast<double>(width) / k_.width, sy = static_cast<double>(height) / k_.height;
  CameraIntrinsics k = k_;
  k.width = width;
  k.height = height;
  k.fx *= sx;
  k.fy *= sy;
  k.cx = (k_.cx + 0.5) * sx - 0.5;
  k.cy = (k_.cy + 0.5) * sy - 0.5;
  return PinholeCamera(k);
}

PinholeCamera PinholeCamera::pyramid_level(int level) const {
  if (level < 0)
    throw InputError("PinholeCamera::pyramid_level: level " + std::to_string(level) + " must not be negative");
  CameraIntrinsics k = k_;
  for (int i = 0; i < level; ++i) {
    k.width = (k.width + 1) / 2;
    k.height = (k.height + 1) / 2;
    k.fx *= 0.5;
    k.fy *= 0.5;
    k.cx *= 0.5;
    k.cy *= 0.5;
  }
  return PinholeCamera(k);
}

}  // namespace qdslam
