// Intrinsics from a map: bundle adjustment with the camera free, then each free parameter's
// marginal standard deviation from the Gauss-Newton information with the landmarks and poses
// eliminated (self_calibration.hpp).
#include "core/mapping/self_calibration.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace qdslam {
namespace {

// Index of each intrinsic in the parameter block [fx, cx, cy, k1, k2] (fy = fx * aspect).
enum Intrinsic : int { kFocal = 0, kCx = 1, kCy = 2, kK1 = 3, kK2 = 4, kIntrinsics = 5 };
constexpr std::array<const char*, kIntrinsics> kNames{"focal", "cx", "cy", "k1", "k2"};

// The BA's Huber threshold on the squared sigma-normalised residual (bundle_adjustment.hpp).
constexpr double kHuberChi2 = 5.991;

// The pixel an observation was made at against the projection with the intrinsics free; the
// coefficients not estimated (p1, p2, k3) and the fy / fx ratio stay the given ones.
struct ProjectionResidual {
  double u, v, sigma, aspect, p1, p2, k3;

  template <class T>
  bool operator()(const T* intr, const T* pose, const T* point, T* r) const {
    T pc[3];
    ceres::AngleAxisRotatePoint(pose, point, pc);
    pc[0] += pose[3];
    pc[1] += pose[4];
    pc[2] += pose[5];
    if (pc[2] <= T(0)) return false;
    const T x = pc[0] / pc[2], y = pc[1] / pc[2];
    const T r2 = x * x + y * y;
    const T radial = T(1) + r2 * (intr[kK1] + r2 * (intr[kK2] + r2 * T(k3)));
    const T xd = x * radial + T(2 * p1) * x * y + T(p2) * (r2 + T(2) * x * x);
    const T yd = y * radial + T(p1) * (r2 + T(2) * y * y) + T(2 * p2) * x * y;
    r[0] = (intr[kFocal] * xd + intr[kCx] - T(u)) / T(sigma);
    r[1] = (intr[kFocal] * T(aspect) * yd + intr[kCy] - T(v)) / T(sigma);
    return true;
  }
};
using ProjectionCost = ceres::AutoDiffCostFunction<ProjectionResidual, 2, kIntrinsics, 6, 3>;

std::array<double, kIntrinsics> intrinsic_values(const CameraIntrinsics& k) {
  return {k.fx, k.cx, k.cy, k.dist[0], k.dist[1]};
}

// `k` with intrinsic `i` set to `v` (the focal length keeps the fy / fx ratio).
void set_intrinsic(CameraIntrinsics& k, int i, double v) {
  switch (i) {
    case kFocal:
      k.fy *= v / k.fx;
      k.fx = v;
      break;
    case kCx:
      k.cx = v;
      break;
    case kCy:
      k.cy = v;
      break;
    case kK1:
      k.dist[0] = v;
      break;
    default:
      k.dist[1] = v;
  }
}

struct Obs {
  std::size_t pose, point;
  double u, v, sigma;
};

// The map as parameter arrays: poses (angle-axis, translation of T_c_w), landmarks, observations.
struct Problem {
  std::vector<std::array<double, 6>> poses;
  std::vector<std::array<double, 3>> points;
  std::vector<Obs> obs;
  std::vector<std::size_t> obs_begin;  // per point: its observations are obs[obs_begin[p] .. obs_begin[p + 1])
  std::size_t gauge_pose = 0;          // the pose whose translation coordinate `gauge_axis` holds the scale
  int gauge_axis = 3;
};

std::array<double, 6> pose_params(const SE3d& T_c_w) {
  const Eigen::AngleAxisd aa(T_c_w.rotation());
  const Eigen::Vector3d w = aa.angle() * aa.axis();
  const Eigen::Vector3d t = T_c_w.translation();
  return {w.x(), w.y(), w.z(), t.x(), t.y(), t.z()};
}

Problem collect(const Map& map) {
  Problem pb;
  std::map<KeyframeId, std::size_t> pose_of;
  std::vector<SE3d> T_c_w;
  for (const auto& [id, kf] : map.keyframes()) {
    if (!kf.frame) continue;
    pose_of[id] = pb.poses.size();
    T_c_w.push_back(kf.T_c_w());
    pb.poses.push_back(pose_params(T_c_w.back()));
  }
  if (pb.poses.size() < 2) return pb;
  // Landmarks in id order, so that the problem (and the estimate) does not depend on hashing.
  std::vector<LandmarkId> ids;
  ids.reserve(map.landmark_count());
  for (const auto& [id, lm] : map.landmarks()) ids.push_back(id);
  std::sort(ids.begin(), ids.end());
  std::vector<Obs> mine;
  for (LandmarkId id : ids) {
    const Landmark& lm = *map.landmark(id);
    mine.clear();
    for (const auto& [kf_id, kp] : lm.observations) {
      const auto it = pose_of.find(kf_id);
      if (it == pose_of.end()) continue;
      if ((T_c_w[it->second] * lm.p_w).z() <= 0) continue;
      const FrameData& f = *map.keyframe(kf_id)->frame;
      const cv::KeyPoint& k = f.keypoints[static_cast<std::size_t>(kp)];
      mine.push_back({it->second, pb.points.size(), k.pt.x, k.pt.y, std::sqrt(f.sigma2(static_cast<std::size_t>(kp)))});
    }
    if (mine.size() < 2) continue;
    pb.obs_begin.push_back(pb.obs.size());
    pb.obs.insert(pb.obs.end(), mine.begin(), mine.end());
    pb.points.push_back({lm.p_w.x(), lm.p_w.y(), lm.p_w.z()});
  }
  pb.obs_begin.push_back(pb.obs.size());
  // Scale: the keyframe farthest from the first keeps the coordinate of its translation that a
  // scaling about the first camera changes most.
  const Eigen::Vector3d c0 = T_c_w[0].inverse().translation();
  double best = -1;
  for (std::size_t i = 1; i < T_c_w.size(); ++i) {
    const Eigen::Vector3d d = T_c_w[i].rotation() * (T_c_w[i].inverse().translation() - c0);
    for (int a = 0; a < 3; ++a) {
      if (std::abs(d[a]) > best) {
        best = std::abs(d[a]);
        pb.gauge_pose = i;
        pb.gauge_axis = 3 + a;
      }
    }
  }
  return pb;
}

struct Solution {
  std::array<double, kIntrinsics> intr{};
  std::array<double, kIntrinsics> sigma{};  // of the free ones; infinity where the information is singular
  double initial_rms_px = 0, final_rms_px = 0;
  bool converged = false;
};

double huber_weight(double chi2) { return chi2 <= kHuberChi2 ? 1.0 : std::sqrt(kHuberChi2 / chi2); }

// RMS pixel error over the observations within the Huber threshold of `params`.
double rms_px(const Problem& pb, const std::vector<std::unique_ptr<ceres::CostFunction>>& costs, const double* intr,
              const std::vector<std::array<double, 6>>& poses, const std::vector<std::array<double, 3>>& points) {
  double sum = 0;
  std::size_t n = 0;
  for (std::size_t p = 0; p + 1 < pb.obs_begin.size(); ++p) {
    for (std::size_t o = pb.obs_begin[p]; o < pb.obs_begin[p + 1]; ++o) {
      const double* params[3] = {intr, poses[pb.obs[o].pose].data(), points[p].data()};
      double r[2];
      if (!costs[o]->Evaluate(params, r, nullptr)) continue;
      const double chi2 = r[0] * r[0] + r[1] * r[1];
      if (chi2 > kHuberChi2) continue;
      sum += chi2 * pb.obs[o].sigma * pb.obs[o].sigma;
      ++n;
    }
  }
  return n ? std::sqrt(sum / static_cast<double>(n)) : 0.0;
}

// Marginal covariance of the free intrinsics: the Gauss-Newton information J^T W J (W: the Huber
// weights) with each landmark eliminated (its 3x3 block pseudo-inverted, so a landmark whose depth
// the views leave open removes that direction only), then the poses by a dense factorisation of
// the reduced system, scaled by the residuals' variance per degree of freedom: the residuals are
// normalised by the keypoints' level scale, not by the noise the images actually have (compressed,
// blurred endoscope video has several times that of clean frames). Returns the standard
// deviations, infinity where they are not defined.
std::array<double, kIntrinsics> intrinsic_sigmas(const Problem& pb,
                                                 const std::vector<std::unique_ptr<ceres::CostFunction>>& costs,
                                                 const std::vector<int>& free, const double* intr,
                                                 const std::vector<std::array<double, 6>>& poses,
                                                 const std::vector<std::array<double, 3>>& points) {
  std::array<double, kIntrinsics> sigma;
  sigma.fill(std::numeric_limits<double>::infinity());
  const int k = static_cast<int>(free.size());
  // Columns: the free intrinsics, then 6 per pose but the first (held) and the gauge coordinate.
  std::vector<std::array<int, 6>> col(poses.size());
  int n = k;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    for (int j = 0; j < 6; ++j) {
      const bool held = i == 0 || (i == pb.gauge_pose && j == pb.gauge_axis);
      col[i][j] = held ? -1 : n++;
    }
  }
  Eigen::MatrixXd S = Eigen::MatrixXd::Zero(n, n);
  struct Coupling {
    std::vector<int> cols;
    Eigen::Matrix<double, Eigen::Dynamic, 3> W;  // J_camera^T J_point
  };
  std::vector<Coupling> couplings;
  double chi2 = 0;  // weighted
  std::size_t rows = 0;
  for (std::size_t p = 0; p + 1 < pb.obs_begin.size(); ++p) {
    Eigen::Matrix3d Hpp = Eigen::Matrix3d::Zero();
    couplings.clear();
    for (std::size_t o = pb.obs_begin[p]; o < pb.obs_begin[p + 1]; ++o) {
      const std::size_t pose = pb.obs[o].pose;
      const double* params[3] = {intr, poses[pose].data(), points[p].data()};
      double r[2];
      Eigen::Matrix<double, 2, kIntrinsics, Eigen::RowMajor> Ji;
      Eigen::Matrix<double, 2, 6, Eigen::RowMajor> Jc;
      Eigen::Matrix<double, 2, 3, Eigen::RowMajor> Jp;
      double* jac[3] = {Ji.data(), Jc.data(), Jp.data()};
      if (!costs[o]->Evaluate(params, r, jac)) continue;
      const double w = huber_weight(r[0] * r[0] + r[1] * r[1]);
      const double s = std::sqrt(w);
      chi2 += w * (r[0] * r[0] + r[1] * r[1]);
      rows += 2;
      Coupling c;
      Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, k + 6);
      for (int a = 0; a < k; ++a) {
        c.cols.push_back(a);
        J.col(static_cast<int>(c.cols.size()) - 1) = s * Ji.col(free[static_cast<std::size_t>(a)]);
      }
      for (int j = 0; j < 6; ++j) {
        if (col[pose][j] < 0) continue;
        c.cols.push_back(col[pose][j]);
        J.col(static_cast<int>(c.cols.size()) - 1) = s * Jc.col(j);
      }
      const int m = static_cast<int>(c.cols.size());
      const Eigen::MatrixXd Jm = J.leftCols(m);
      const Eigen::MatrixXd JtJ = Jm.transpose() * Jm;
      for (int a = 0; a < m; ++a)
        for (int b = 0; b < m; ++b) S(c.cols[a], c.cols[b]) += JtJ(a, b);
      const Eigen::Matrix<double, 2, 3> Jps = s * Jp;
      Hpp += Jps.transpose() * Jps;
      c.W = Jm.transpose() * Jps;
      couplings.push_back(std::move(c));
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(Hpp);
    const Eigen::Vector3d ev = es.eigenvalues();
    Eigen::Vector3d inv = Eigen::Vector3d::Zero();
    for (int i = 0; i < 3; ++i)
      if (ev[i] > 1e-9 * ev.maxCoeff() && ev[i] > 0) inv[i] = 1.0 / ev[i];
    const Eigen::Matrix3d Hinv = es.eigenvectors() * inv.asDiagonal() * es.eigenvectors().transpose();
    for (const Coupling& a : couplings) {
      const Eigen::MatrixXd AH = a.W * Hinv;
      for (const Coupling& b : couplings) {
        const Eigen::MatrixXd D = AH * b.W.transpose();
        for (std::size_t i = 0; i < a.cols.size(); ++i)
          for (std::size_t j = 0; j < b.cols.size(); ++j)
            S(a.cols[i], b.cols[j]) -= D(static_cast<int>(i), static_cast<int>(j));
      }
    }
  }
  // A relative damping far below the information keeps a pose the landmarks do not pin (or
  // rounding in the eliminations) from making the factorisation fail; it moves the result by
  // about that fraction.
  for (int i = 0; i < n; ++i) S(i, i) *= 1.0 + 1e-9;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(S);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return sigma;
  const Eigen::MatrixXd X = ldlt.solve(Eigen::MatrixXd::Identity(n, k));
  const double unknowns = static_cast<double>(n) + 3.0 * static_cast<double>(points.size());
  if (static_cast<double>(rows) <= unknowns) return sigma;
  const double noise = chi2 / (static_cast<double>(rows) - unknowns);
  for (int a = 0; a < k; ++a) {
    const double var = X(a, a) * noise;
    if (std::isfinite(var) && var > 0)
      sigma[static_cast<std::size_t>(free[static_cast<std::size_t>(a)])] = std::sqrt(var);
  }
  return sigma;
}

Solution solve(const Problem& pb, const CameraIntrinsics& given, const std::vector<int>& free, int iterations) {
  Solution sol;
  sol.intr = intrinsic_values(given);
  auto poses = pb.poses;
  auto points = pb.points;
  const ProjectionResidual base{0, 0, 1, given.fy / given.fx, given.dist[2], given.dist[3], given.dist[4]};
  std::vector<std::unique_ptr<ceres::CostFunction>> costs;
  costs.reserve(pb.obs.size());
  for (const Obs& o : pb.obs) {
    ProjectionResidual r = base;
    r.u = o.u;
    r.v = o.v;
    r.sigma = o.sigma;
    costs.push_back(std::make_unique<ProjectionCost>(new ProjectionResidual(r)));
  }
  sol.initial_rms_px = rms_px(pb, costs, sol.intr.data(), poses, points);

  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  ceres::HuberLoss huber(std::sqrt(kHuberChi2));
  for (std::size_t p = 0; p + 1 < pb.obs_begin.size(); ++p)
    for (std::size_t o = pb.obs_begin[p]; o < pb.obs_begin[p + 1]; ++o)
      problem.AddResidualBlock(costs[o].get(), &huber, sol.intr.data(), poses[pb.obs[o].pose].data(), points[p].data());
  if (problem.HasParameterBlock(poses[0].data())) problem.SetParameterBlockConstant(poses[0].data());
  if (problem.HasParameterBlock(poses[pb.gauge_pose].data()))
    problem.SetManifold(poses[pb.gauge_pose].data(), new ceres::SubsetManifold(6, {pb.gauge_axis}));
  std::vector<int> held;
  for (int i = 0; i < kIntrinsics; ++i)
    if (std::find(free.begin(), free.end(), i) == free.end()) held.push_back(i);
  if (!problem.HasParameterBlock(sol.intr.data())) {
    return sol;  // no observation (not converged)
  } else if (held.size() == kIntrinsics) {
    problem.SetParameterBlockConstant(sol.intr.data());
  } else if (!held.empty()) {
    problem.SetManifold(sol.intr.data(), new ceres::SubsetManifold(kIntrinsics, held));
  }
  ceres::Solver::Options so;
  so.max_num_iterations = iterations;
  so.num_threads = 1;  // bit-for-bit deterministic
  so.logging_type = ceres::SILENT;
  so.linear_solver_type = ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)
                              ? ceres::SPARSE_SCHUR
                              : ceres::ITERATIVE_SCHUR;
  if (so.linear_solver_type == ceres::ITERATIVE_SCHUR) so.preconditioner_type = ceres::SCHUR_JACOBI;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  sol.converged = summary.IsSolutionUsable();
  sol.final_rms_px = rms_px(pb, costs, sol.intr.data(), poses, points);
  if (sol.converged && !free.empty()) sol.sigma = intrinsic_sigmas(pb, costs, free, sol.intr.data(), poses, points);
  return sol;
}

}  // namespace

IntrinsicsEstimate estimate_intrinsics(const Map& map, const PinholeCamera& camera,
                                       const SelfCalibrationConfig& config) {
  IntrinsicsEstimate est;
  const CameraIntrinsics& given = camera.intrinsics();
  est.intrinsics = given;
  std::vector<int> free;
  if (config.focal) free.push_back(kFocal);
  if (config.principal_point) {
    free.push_back(kCx);
    free.push_back(kCy);
  }
  if (config.k1) free.push_back(kK1);
  if (config.k2) free.push_back(kK2);
  if (free.empty()) {
    est.message = "no intrinsic is set to be estimated (mapping.self_calibration)";
    return est;
  }
  const Problem pb = collect(map);
  est.keyframes = static_cast<int>(pb.poses.size());
  est.landmarks = static_cast<int>(pb.points.size());
  est.observations = static_cast<int>(pb.obs.size());
  if (est.keyframes < config.min_keyframes) {
    est.message = "the map has " + std::to_string(est.keyframes) + " keyframes with features, fewer than " +
                  std::to_string(config.min_keyframes) + " (mapping.self_calibration.min_keyframes)";
    return est;
  }
  if (pb.points.empty()) {
    est.message = "no landmark of the map is seen by two of its keyframes";
    return est;
  }
  const std::array<double, kIntrinsics> given_values = intrinsic_values(given);
  const auto bound = [&](int i) {
    if (i == kFocal) return config.max_focal_sigma * given.fx;
    if (i == kCx || i == kCy) return config.max_principal_point_sigma_px;
    return config.max_distortion_sigma;
  };
  // Far outside what a lens could be off by: a solution there fits something other than the camera.
  const auto plausible = [&](int i, double v) {
    if (i == kFocal) return v > 0.7 * given.fx && v < 1.0 / 0.7 * given.fx;
    if (i == kCx) return std::abs(v - given.cx) < 0.1 * given.width;
    if (i == kCy) return std::abs(v - given.cy) < 0.1 * given.height;
    return std::abs(v) < 1.0;
  };
  std::vector<IntrinsicsEstimate::Parameter> set_aside;
  Solution sol;
  while (true) {
    sol = solve(pb, given, free, config.iterations);
    ++est.solves;
    if (!sol.converged) {
      est.message = "the bundle adjustment did not converge";
      return est;
    }
    std::vector<int> keep;
    for (int i : free) {
      const auto u = static_cast<std::size_t>(i);
      std::string kept;
      if (!(sol.sigma[u] <= bound(i))) {
        kept = "not constrained by the map (sd above the bound)";
      } else if (!plausible(i, sol.intr[u])) {
        kept = "implausible estimate";
      } else if (std::abs(sol.intr[u] - given_values[u]) < config.min_significance * sol.sigma[u]) {
        kept = "agrees with the given value";
      }
      if (kept.empty()) {
        keep.push_back(i);
      } else {
        set_aside.push_back({kNames[u], given_values[u], sol.intr[u], sol.sigma[u], false, kept});
      }
    }
    if (keep.size() == free.size()) break;
    // Without the parameters set aside the others' uncertainty changes (they correlate): solved again.
    free = std::move(keep);
    if (free.empty()) break;
  }
  est.ok = true;
  est.initial_rms_px = sol.initial_rms_px;
  est.final_rms_px = free.empty() ? sol.initial_rms_px : sol.final_rms_px;
  for (int i : free) {
    const auto u = static_cast<std::size_t>(i);
    est.parameters.push_back({kNames[u], given_values[u], sol.intr[u], sol.sigma[u], true, {}});
    set_intrinsic(est.intrinsics, i, sol.intr[u]);
  }
  est.parameters.insert(est.parameters.end(), set_aside.begin(), set_aside.end());
  if (est.parameters.empty() || !est.parameters.front().refined)
    est.message = "no intrinsic refined; the given ones are kept";
  return est;
}

}  // namespace qdslam
