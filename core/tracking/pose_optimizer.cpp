// Pose-only Levenberg-Marquardt on SE(3) (see pose_optimizer.hpp).
#include "core/tracking/pose_optimizer.hpp"

#include "core/geometry/so3.hpp"

#include <Eigen/Cholesky>
#include <Eigen/SVD>
#include <cmath>

namespace qdslam {
namespace detail {

Eigen::Matrix3d so3_exp(const Eigen::Vector3d& w) { return qdslam::so3_exp(w); }

SE3d se3_exp(const Vector6d& xi) {
  const Eigen::Vector3d v = xi.head<3>();
  const Eigen::Vector3d w = xi.tail<3>();
  const So3Coefficients k = so3_coefficients(w);  // R = I + a W + b W^2, V = I + b W + c W^2
  const Eigen::Matrix3d W = skew(w);
  const Eigen::Matrix3d W2 = W * W;
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::Matrix3d::Identity() + k.a * W + k.b * W2;
  T.translation() = (Eigen::Matrix3d::Identity() + k.b * W + k.c * W2) * v;
  return T;
}

Eigen::Vector2d pose_residual(const Eigen::Vector3d& p_c, const Eigen::Vector2d& xn, double fx, double fy,
                              double sigma) {
  const double iz = 1.0 / p_c.z();
  return {fx * (p_c.x() * iz - xn.x()) / sigma, fy * (p_c.y() * iz - xn.y()) / sigma};
}

Eigen::Matrix<double, 2, 6> pose_jacobian(const Eigen::Vector3d& p_c, double fx, double fy, double sigma) {
  // d p_c / d xi = [I, -skew(p_c)] under the left perturbation; chained with the projection.
  const double iz = 1.0 / p_c.z();
  const double x = p_c.x() * iz, y = p_c.y() * iz;
  const double ax = fx / sigma, ay = fy / sigma;
  Eigen::Matrix<double, 2, 6> J;
  J << ax * iz, 0, -ax * x * iz, -ax * x * y, ax * (1 + x * x), -ax * y,  //
      0, ay * iz, -ay * y * iz, -ay * (1 + y * y), ay * x * y, ay * x;
  return J;
}

}  // namespace detail

namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using detail::Vector6d;

// Points this close to (or behind) the camera plane have no usable projection.
constexpr double kMinDepth = 1e-9;

bool finite_pose(const SE3d& T) { return T.matrix().allFinite(); }

bool usable(const PoseObservation& o) {
  return o.p_w.allFinite() && o.xn.allFinite() && std::isfinite(o.sigma) && o.sigma > 0;
}

struct Problem {
  const std::vector<PoseObservation>& obs;
  const std::vector<char>& active;
  double fx, fy;
  double delta;  // Huber delta; <= 0 for plain least squares
  double behind_cost;
};

// Robust cost at T and, if H is given, the weighted normal equations (H, b) of the active residuals.
// An active point behind the camera adds a constant cost (the outlier level) so that a step pushing
// inliers behind the camera is not mistaken for an improvement.
double evaluate(const Problem& p, const SE3d& T, Matrix6d* H, Vector6d* b) {
  const Eigen::Matrix3d R = T.linear();
  const Eigen::Vector3d t = T.translation();
  const double d2 = p.delta * p.delta;
  double cost = 0;
  if (H) {
    H->setZero();
    b->setZero();
  }
  for (std::size_t i = 0; i < p.obs.size(); ++i) {
    if (!p.active[i]) continue;
    const PoseObservation& o = p.obs[i];
    const Eigen::Vector3d pc = R * o.p_w + t;
    if (pc.z() <= kMinDepth) {
      cost += p.behind_cost;
      continue;
    }
    // Residual and Jacobian written out together (same as detail::pose_residual / pose_jacobian):
    // this loop is the per-frame hot spot of tracking.
    const double iz = 1.0 / pc.z();
    const double x = pc.x() * iz, y = pc.y() * iz;
    const double is = 1.0 / o.sigma;
    const double ax = p.fx * is, ay = p.fy * is;
    const double rx = ax * (x - o.xn.x()), ry = ay * (y - o.xn.y());
    const double e2 = rx * rx + ry * ry;
    double w = 1.0;
    if (p.delta > 0 && e2 > d2) {
      const double e = std::sqrt(e2);
      w = p.delta / e;
      cost += 2.0 * p.delta * e - d2;
    } else {
      cost += e2;
    }
    if (H) {
      const double j0[6] = {ax * iz, 0.0, -ax * x * iz, -ax * x * y, ax * (1 + x * x), -ax * y};
      const double j1[6] = {0.0, ay * iz, -ay * y * iz, -ay * (1 + y * y), ay * x * y, ay * x};
      for (int c = 0; c < 6; ++c) {
        const double u0 = w * j0[c], u1 = w * j1[c];
        for (int k = c; k < 6; ++k) (*H)(k, c) += u0 * j0[k] + u1 * j1[k];
        (*b)(c) += u0 * rx + u1 * ry;
      }
    }
  }
  if (H) H->triangularView<Eigen::StrictlyUpper>() = H->transpose();
  return cost;
}

// Levenberg-Marquardt with Marquardt's diagonal scaling; returns the refined pose.
SE3d run_lm(const Problem& p, SE3d T, int iterations) {
  Matrix6d H, H_new;
  Vector6d b, b_new;
  double cost = evaluate(p, T, &H, &b);
  double lambda = 1e-5;
  for (int it = 0; it < iterations; ++it) {
    Matrix6d A = H;
    A.diagonal() += lambda * (H.diagonal().array() + 1e-9).matrix();
    const Vector6d step = A.ldlt().solve(-b);
    if (!step.allFinite()) {
      lambda *= 10;
      continue;
    }
    const SE3d T_new = detail::se3_exp(step) * T;
    const double cost_new = evaluate(p, T_new, &H_new, &b_new);
    // Far below any pixel-level effect: 1e-10 rad / scene units, or a relative cost change of 1e-10.
    const bool converged = step.squaredNorm() < 1e-20;
    if (std::isfinite(cost_new) && cost_new <= cost) {
      const double gain = cost - cost_new;
      T = T_new;
      std::swap(H, H_new);
      std::swap(b, b_new);
      lambda = std::max(lambda * 0.1, 1e-12);
      const bool stalled = gain <= 1e-10 * cost;
      cost = cost_new;
      if (converged || stalled) break;
    } else {
      if (converged) break;
      lambda *= 10;
      if (lambda > 1e12) break;
    }
  }
  return T;
}

}  // namespace

SE3d orthonormalized(const SE3d& T) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(T.linear(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0) {
    Eigen::Matrix3d U = svd.matrixU();
    U.col(2) = -U.col(2);
    R = U * svd.matrixV().transpose();
  }
  SE3d out = SE3d::Identity();
  out.linear() = R;
  out.translation() = T.translation();
  return out;
}

PoseOptimizationResult optimize_pose(const SE3d& T_c_w_initial, const std::vector<PoseObservation>& obs, double fx,
                                     double fy, const PoseOptimizerOptions& options) {
  PoseOptimizationResult res;
  res.inlier.assign(obs.size(), 0);
  const bool pose_ok = finite_pose(T_c_w_initial);
  res.T_c_w = pose_ok ? T_c_w_initial : SE3d::Identity();
  if (!pose_ok || !std::isfinite(fx) || !std::isfinite(fy) || fx <= 0 || fy <= 0) return res;

  std::vector<char> valid(obs.size(), 0);
  int n_valid = 0;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    valid[i] = usable(obs[i]) ? 1 : 0;
    n_valid += valid[i];
  }
  if (n_valid < 3) return res;

  const double chi2 = options.chi2_threshold;
  std::vector<char> active(obs.size(), 0);
  // Reclassifies every usable observation at T; returns the inlier count.
  auto classify = [&](const SE3d& T, std::vector<char>& flags) {
    int n = 0;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      flags[i] = 0;
      if (!valid[i]) continue;
      const Eigen::Vector3d pc = T * obs[i].p_w;
      if (pc.z() <= kMinDepth) continue;
      if (detail::pose_residual(pc, obs[i].xn, fx, fy, obs[i].sigma).squaredNorm() > chi2) continue;
      flags[i] = 1;
      ++n;
    }
    return n;
  };

  // The first round starts from every usable point in front of the camera: the initial pose may be
  // rough, so a large residual is not yet evidence of an outlier.
  const SE3d T_start = orthonormalized(T_c_w_initial);
  int n_active = 0;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    active[i] = valid[i] && (T_start * obs[i].p_w).z() > kMinDepth;
    n_active += active[i];
  }

  SE3d T = T_start;
  const int rounds = std::max(1, options.rounds);
  for (int round = 0; round < rounds; ++round) {
    if (n_active < 3) break;
    const bool robust = options.robust && round + 1 < rounds;
    const Problem p{obs, active, fx, fy, robust ? std::sqrt(chi2) : 0.0, chi2};
    const SE3d T_new = run_lm(p, T, options.iterations_per_round);
    if (!finite_pose(T_new)) break;
    T = T_new;
    n_active = classify(T, active);
  }

  T = orthonormalized(T);
  res.T_c_w = T;
  res.inliers = classify(T, res.inlier);
  double sum2 = 0;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    if (!res.inlier[i]) continue;
    sum2 += (obs[i].sigma * detail::pose_residual(T * obs[i].p_w, obs[i].xn, fx, fy, obs[i].sigma)).squaredNorm();
  }
  res.final_rms_px = res.inliers > 0 ? std::sqrt(sum2 / res.inliers) : 0.0;
  res.ok = res.inliers >= std::max(3, options.min_inliers);
  return res;
}

}  // namespace qdslam
