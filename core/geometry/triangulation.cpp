// Two-view triangulation (see triangulation.hpp).
#include "core/geometry/triangulation.hpp"

#include <Eigen/SVD>
#include <cmath>
#include <limits>

namespace qdslam {

std::optional<Eigen::Vector3d> triangulate_dlt(const SE3d& T_a_w, const SE3d& T_b_w, const Eigen::Vector2d& xa,
                                               const Eigen::Vector2d& xb) {
  const Eigen::Matrix<double, 3, 4> Pa = T_a_w.matrix().topRows<3>();
  const Eigen::Matrix<double, 3, 4> Pb = T_b_w.matrix().topRows<3>();
  Eigen::Matrix4d A;
  A.row(0) = xa.x() * Pa.row(2) - Pa.row(0);
  A.row(1) = xa.y() * Pa.row(2) - Pa.row(1);
  A.row(2) = xb.x() * Pb.row(2) - Pb.row(0);
  A.row(3) = xb.y() * Pb.row(2) - Pb.row(1);
  const Eigen::JacobiSVD<Eigen::Matrix4d> svd(A, Eigen::ComputeFullV);
  const Eigen::Vector4d X = svd.matrixV().col(3);
  if (std::abs(X(3)) < 1e-12 * X.head<3>().norm() || !X.allFinite()) return std::nullopt;
  const Eigen::Vector3d p = X.head<3>() / X(3);
  if (!p.allFinite()) return std::nullopt;
  return p;
}

double parallax_angle(const Eigen::Vector3d& p_w, const Eigen::Vector3d& center_a, const Eigen::Vector3d& center_b) {
  const Eigen::Vector3d ra = p_w - center_a, rb = p_w - center_b;
  const double n = ra.norm() * rb.norm();
  if (n <= 0) return 0.0;
  return std::acos(std::clamp(ra.dot(rb) / n, -1.0, 1.0));
}

double reprojection_error2(const SE3d& T_c_w, const Eigen::Vector3d& p_w, const Eigen::Vector2d& xn, double fx,
                           double fy) {
  const Eigen::Vector3d p_c = T_c_w * p_w;
  if (p_c.z() <= 0) return std::numeric_limits<double>::infinity();
  const double ex = fx * (p_c.x() / p_c.z() - xn.x()), ey = fy * (p_c.y() / p_c.z() - xn.y());
  return ex * ex + ey * ey;
}

}  // namespace qdslam
