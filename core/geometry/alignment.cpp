// Umeyama and Horn absolute orientation (see alignment.hpp).
#include "core/geometry/alignment.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <cmath>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

// A set counts as a single point when its variance is below (1e-10 · coordinate magnitude)²,
// and as collinear when its second principal variance is below 1e-12 of the first (a 1e-6
// ratio of standard deviations): the eigen solver's own error is ~1e-16 of the largest value,
// so exact collinear data lands far below, and real motion with a second direction far above.
constexpr double kIdenticalRatio = 1e-20;
constexpr double kCollinearRatio = 1e-12;

struct Centred {
  Eigen::Vector3d mean_src = Eigen::Vector3d::Zero();
  Eigen::Vector3d mean_dst = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cross = Eigen::Matrix3d::Zero();  // Σ (dst−μd)(src−μs)ᵀ / n
  double var_src = 0.0;                             // Σ |src−μs|² / n
  double var_dst = 0.0;
};

void check_spread(const Eigen::Matrix3d& cov, const Eigen::Vector3d& mean, const char* which) {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov, Eigen::EigenvaluesOnly);
  const Eigen::Vector3d ev = eig.eigenvalues();  // ascending
  const double magnitude = std::max(1.0, mean.squaredNorm());
  if (ev(2) <= kIdenticalRatio * magnitude)
    throw InputError(std::string("alignment: all ") + which + " points are identical; the transform is not determined");
  if (ev(1) <= kCollinearRatio * ev(2))
    throw InputError(std::string("alignment: the ") + which +
                     " points are collinear; the rotation about their line is not determined");
}

Centred centre(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  if (src.size() != dst.size())
    throw InputError("alignment: " + std::to_string(src.size()) + " source points but " + std::to_string(dst.size()) +
                     " destination points");
  if (src.size() < 3) throw InputError("alignment: need at least 3 point pairs, got " + std::to_string(src.size()));
  Centred c;
  for (std::size_t i = 0; i < src.size(); ++i) {
    if (!src[i].allFinite() || !dst[i].allFinite())
      throw InputError("alignment: point pair " + std::to_string(i) + " is not finite");
    c.mean_src += src[i];
    c.mean_dst += dst[i];
  }
  const auto n = static_cast<double>(src.size());
  c.mean_src /= n;
  c.mean_dst /= n;
  Eigen::Matrix3d cov_src = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d cov_dst = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < src.size(); ++i) {
    const Eigen::Vector3d a = src[i] - c.mean_src;
    const Eigen::Vector3d b = dst[i] - c.mean_dst;
    c.cross += b * a.transpose();
    cov_src += a * a.transpose();
    cov_dst += b * b.transpose();
  }
  c.cross /= n;
  cov_src /= n;
  cov_dst /= n;
  c.var_src = cov_src.trace();
  c.var_dst = cov_dst.trace();
  check_spread(cov_src, c.mean_src, "source");
  check_spread(cov_dst, c.mean_dst, "destination");
  return c;
}

}  // namespace

Sim3 umeyama_alignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                       bool with_scale) {
  const Centred c = centre(src, dst);
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(c.cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d d = svd.singularValues();
  if (d(1) <= 1e-12 * d(0))
    throw InputError("alignment: the point sets are uncorrelated in two directions; the rotation is not determined");
  Eigen::Vector3d signs = Eigen::Vector3d::Ones();
  // A reflection would fit better when the sets are mirrored; the closest proper rotation flips
  // the axis of the smallest singular value (Umeyama's S matrix).
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) signs(2) = -1.0;
  Sim3 T;
  T.R = svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
  T.s = with_scale ? d.dot(signs) / c.var_src : 1.0;
  T.t = c.mean_dst - T.s * (T.R * c.mean_src);
  return T;
}

Sim3 horn_alignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst, bool with_scale) {
  const Centred c = centre(src, dst);
  // Horn's S_ab = Σ src'_a dst'_b is the transpose of our cross-covariance.
  const Eigen::Matrix3d S = c.cross.transpose();
  const double sxx = S(0, 0), sxy = S(0, 1), sxz = S(0, 2);
  const double syx = S(1, 0), syy = S(1, 1), syz = S(1, 2);
  const double szx = S(2, 0), szy = S(2, 1), szz = S(2, 2);
  Eigen::Matrix4d N;
  N << sxx + syy + szz, syz - szy, szx - sxz, sxy - syx,  //
      syz - szy, sxx - syy - szz, sxy + syx, szx + sxz,   //
      szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy,  //
      sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(N);
  const Eigen::Vector4d ev = eig.eigenvalues();
  if (ev(3) - ev(2) <= 1e-12 * (std::abs(ev(3)) + std::abs(ev(0))))
    throw InputError("alignment: the largest quaternion eigenvalue is repeated; the rotation is not determined");
  const Eigen::Vector4d q = eig.eigenvectors().col(3);
  Sim3 T;
  T.R = Eigen::Quaterniond(q(0), q(1), q(2), q(3)).normalized().toRotationMatrix();
  T.s = with_scale ? (T.R.transpose() * c.cross).trace() / c.var_src : 1.0;
  T.t = c.mean_dst - T.s * (T.R * c.mean_src);
  return T;
}

}  // namespace qdslam
