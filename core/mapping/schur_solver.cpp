// Levenberg-Marquardt with the points eliminated (see schur_solver.hpp).
#include "core/mapping/schur_solver.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/geometry/so3.hpp"

namespace qdslam::detail {
namespace {

using Mat63 = Eigen::Matrix<double, 6, 3>;
using Mat66 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Observation = SchurProblem::Observation;

// Ceres' defaults, so that a switch of solver changes the arithmetic, not the stopping rule (the
// function tolerance is the caller's: Ceres' 1e-6 by default).
constexpr double kParameterTolerance = 1e-8;
constexpr double kGradientTolerance = 1e-10;
constexpr double kInitialLambda = 1e-4;  // 1 / Ceres' initial trust-region radius
constexpr double kMaxLambda = 1e32;
constexpr double kMinDiagonal = 1e-6, kMaxDiagonal = 1e32;  // of the Marquardt scaling
constexpr double kMinRelativeDecrease = 1e-3;               // of the cost, against the model's

double huber_rho(double s, double d) { return s <= d * d ? s : 2 * d * std::sqrt(s) - d * d; }
double huber_weight(double s, double d) { return s <= d * d ? 1.0 : d / std::sqrt(s); }

struct State {
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t, points;
};

// The residual in sigma units; false when the point is not in front of the camera.
bool residual(const Observation& o, const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const Eigen::Vector3d& X,
              Eigen::Vector3d& pc, Eigen::Vector2d& r) {
  pc = R * X + t;
  if (!(pc.z() > 0)) return false;
  const double iz = 1.0 / pc.z();
  r = {o.ax * (pc.x() * iz - o.xn.x()), o.ay * (pc.y() * iz - o.xn.y())};
  return std::isfinite(r.x()) && std::isfinite(r.y());
}

// 1/2 sum rho(|r|^2); infinity when a point is behind a camera.
double cost_of(const SchurProblem& p, const State& s) {
  double sum = 0;
  Eigen::Vector3d pc;
  Eigen::Vector2d r;
  for (const Observation& o : p.observations) {
    if (!residual(o, s.R[o.pose], s.t[o.pose], s.points[o.point], pc, r))
      return std::numeric_limits<double>::infinity();
    sum += huber_rho(r.squaredNorm(), p.huber_delta);
  }
  return 0.5 * sum;
}

// Gauss-Newton blocks of the robust cost at one state, with the Huber weight on each residual
// (Ceres applies the same: its second-order correction vanishes for the Huber loss).
struct Linearization {
  std::vector<Mat66> Hcc;  // per free pose
  std::vector<Vec6> gc;
  std::vector<Eigen::Matrix3d> Hll;  // per point
  std::vector<Eigen::Vector3d> gl;
  std::vector<Mat63> Hcl;  // per observation; unused when its pose is constant
  double max_gradient = 0;
};

void linearize(const SchurProblem& p, const State& s, const std::vector<int>& free_index, Linearization& L) {
  const std::size_t n_free = L.Hcc.size();
  std::fill(L.Hcc.begin(), L.Hcc.end(), Mat66::Zero());
  std::fill(L.gc.begin(), L.gc.end(), Vec6::Zero());
  std::fill(L.Hll.begin(), L.Hll.end(), Eigen::Matrix3d::Zero());
  std::fill(L.gl.begin(), L.gl.end(), Eigen::Vector3d::Zero());
  Eigen::Vector3d pc;
  Eigen::Vector2d r;
  for (std::size_t i = 0; i < p.observations.size(); ++i) {
    const Observation& o = p.observations[i];
    const Eigen::Matrix3d& R = s.R[o.pose];
    const Eigen::Vector3d& X = s.points[o.point];
    if (!residual(o, R, s.t[o.pose], X, pc, r)) continue;  // cannot happen at an accepted state
    const double w = huber_weight(r.squaredNorm(), p.huber_delta);
    const double iz = 1.0 / pc.z(), x = pc.x() * iz, y = pc.y() * iz;
    Eigen::Matrix<double, 2, 3> Jpi;
    Jpi << o.ax * iz, 0, -o.ax * x * iz, 0, o.ay * iz, -o.ay * y * iz;
    const Eigen::Matrix<double, 2, 3> Jl = Jpi * R;  // d r / d X
    L.Hll[o.point].noalias() += w * Jl.transpose() * Jl;
    L.gl[o.point].noalias() += w * Jl.transpose() * r;
    const int k = free_index[o.pose];
    if (k < 0) continue;
    // Pose perturbation R <- R exp(dw), t <- t + dt: d pc / d dw = -R [X]x, d pc / d dt = I.
    Eigen::Matrix<double, 2, 6> Jc;
    Jc.leftCols<3>() = -Jl * skew(X);
    Jc.rightCols<3>() = Jpi;
    L.Hcc[static_cast<std::size_t>(k)].noalias() += w * Jc.transpose() * Jc;
    L.gc[static_cast<std::size_t>(k)].noalias() += w * Jc.transpose() * r;
    L.Hcl[i].noalias() = w * Jc.transpose() * Jl;
  }
  double g = 0;
  for (std::size_t k = 0; k < n_free; ++k) g = std::max(g, L.gc[k].cwiseAbs().maxCoeff());
  for (const auto& v : L.gl) g = std::max(g, v.cwiseAbs().maxCoeff());
  L.max_gradient = g;
}

template <int N>
Eigen::Matrix<double, N, 1> marquardt_diagonal(const Eigen::Matrix<double, N, N>& H) {
  return H.diagonal().cwiseMax(kMinDiagonal).cwiseMin(kMaxDiagonal);
}

struct Step {
  std::vector<Vec6> dc;  // per free pose
  std::vector<Eigen::Vector3d> dl;
  double model_decrease = 0;  // of the linearised cost
  double norm = 0;
};

struct PointRange {
  std::uint32_t point;
  std::size_t begin, end;
};

// Solves (H + lambda D) d = -g with the points eliminated; false when the reduced system is not
// positive definite (then a larger lambda is tried).
bool solve_step(const SchurProblem& p, const Linearization& L, const std::vector<PointRange>& ranges,
                const std::vector<int>& free_index, double lambda, Step& step) {
  const std::size_t n_free = L.Hcc.size();
  const auto n = static_cast<Eigen::Index>(6 * n_free);
  Eigen::MatrixXd S = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd b(n);
  for (std::size_t k = 0; k < n_free; ++k) {
    const auto o = static_cast<Eigen::Index>(6 * k);
    S.block<6, 6>(o, o) = L.Hcc[k];
    S.block<6, 6>(o, o).diagonal() += lambda * marquardt_diagonal<6>(L.Hcc[k]);
    b.segment<6>(o) = -L.gc[k];
  }
  std::vector<Eigen::Matrix3d> V_inv(L.Hll.size());
  std::vector<Mat63> Y;          // per free observation of the point: Hcl V^-1
  std::vector<Eigen::Index> at;  // its pose's row in S
  std::vector<std::size_t> obs;  // its index into the observations
  for (const PointRange& pr : ranges) {
    Eigen::Matrix3d V = L.Hll[pr.point];
    V.diagonal() += lambda * marquardt_diagonal<3>(V);
    Eigen::Matrix3d& Vi = V_inv[pr.point];
    bool invertible = false;
    double det = 0;
    V.computeInverseAndDetWithCheck(Vi, det, invertible);
    if (!invertible || !Vi.allFinite()) return false;
    Y.clear();
    at.clear();
    obs.clear();
    for (std::size_t i = pr.begin; i < pr.end; ++i) {
      const int k = free_index[p.observations[i].pose];
      if (k < 0) continue;
      Y.push_back(L.Hcl[i] * Vi);
      at.push_back(static_cast<Eigen::Index>(6 * k));
      obs.push_back(i);
      b.segment<6>(at.back()).noalias() += Y.back() * L.gl[pr.point];
    }
    for (std::size_t a = 0; a < Y.size(); ++a) {
      for (std::size_t c = 0; c <= a; ++c) {
        // Only the lower triangle is filled: the Cholesky factorisation reads no other. The block
        // is formed in a fixed-size temporary and subtracted once: Eigen evaluates a product into
        // a block of the dynamic matrix as three rank-one updates, each a pass over the block in
        // memory, which made this loop the slowest part of solve_step().
        if (at[a] >= at[c]) {
          const Mat66 block = Y[a] * L.Hcl[obs[c]].transpose();
          S.block<6, 6>(at[a], at[c]) -= block;
        } else {
          const Mat66 block = L.Hcl[obs[c]] * Y[a].transpose();
          S.block<6, 6>(at[c], at[a]) -= block;
        }
      }
    }
  }
  Eigen::VectorXd dc(n);
  if (n > 0) {
    const Eigen::LLT<Eigen::MatrixXd, Eigen::Lower> llt(S);
    if (llt.info() != Eigen::Success) return false;
    dc = llt.solve(b);
    if (!dc.allFinite()) return false;
  }
  step.dc.resize(n_free);
  double norm2 = 0, g_dot_d = 0, d_D_d = 0;
  for (std::size_t k = 0; k < n_free; ++k) {
    step.dc[k] = dc.segment<6>(static_cast<Eigen::Index>(6 * k));
    norm2 += step.dc[k].squaredNorm();
    g_dot_d += L.gc[k].dot(step.dc[k]);
    d_D_d += step.dc[k].dot(marquardt_diagonal<6>(L.Hcc[k]).cwiseProduct(step.dc[k]));
  }
  step.dl.assign(L.Hll.size(), Eigen::Vector3d::Zero());
  for (const PointRange& pr : ranges) {
    Eigen::Vector3d rhs = -L.gl[pr.point];
    for (std::size_t i = pr.begin; i < pr.end; ++i) {
      const int k = free_index[p.observations[i].pose];
      if (k >= 0) rhs.noalias() -= L.Hcl[i].transpose() * step.dc[static_cast<std::size_t>(k)];
    }
    const Eigen::Vector3d d = V_inv[pr.point] * rhs;
    if (!d.allFinite()) return false;
    step.dl[pr.point] = d;
    norm2 += d.squaredNorm();
    g_dot_d += L.gl[pr.point].dot(d);
    d_D_d += d.dot(marquardt_diagonal<3>(L.Hll[pr.point]).cwiseProduct(d));
  }
  step.norm = std::sqrt(norm2);
  // With (H + lambda D) d = -g: the model's decrease -g'd - d'Hd/2 = (-g'd + lambda d'Dd) / 2.
  step.model_decrease = 0.5 * (-g_dot_d + lambda * d_D_d);
  return true;
}

void apply(const SchurProblem& p, const State& from, const Step& step, const std::vector<int>& free_index, State& to) {
  to = from;
  for (std::size_t i = 0; i < p.R.size(); ++i) {
    const int k = free_index[i];
    if (k < 0) continue;
    const Vec6& d = step.dc[static_cast<std::size_t>(k)];
    to.R[i] = from.R[i] * so3_exp(d.head<3>());
    to.t[i] = from.t[i] + d.tail<3>();
  }
  for (std::size_t j = 0; j < p.points.size(); ++j) to.points[j] = from.points[j] + step.dl[j];
}

double parameter_norm(const State& s) {
  double n2 = 0;
  for (const auto& t : s.t) n2 += t.squaredNorm();
  for (const auto& x : s.points) n2 += x.squaredNorm();
  return std::sqrt(n2);
}

}  // namespace

SchurSummary solve_schur(SchurProblem& p, int max_iterations, const std::atomic<bool>* stop,
                         double function_tolerance) {
  SchurSummary sum;
  const std::size_t n_poses = p.R.size();
  if (p.t.size() != n_poses || p.constant.size() != n_poses) {
    sum.message = "pose arrays of different sizes";
    return sum;
  }
  std::vector<PointRange> ranges;
  std::vector<char> seen(p.points.size(), 0);
  for (std::size_t i = 0; i < p.observations.size(); ++i) {
    const Observation& o = p.observations[i];
    if (o.pose >= n_poses || o.point >= p.points.size()) {
      sum.message = "observation " + std::to_string(i) + " refers to a missing pose or point";
      return sum;
    }
    if (!ranges.empty() && ranges.back().point == o.point) {
      ranges.back().end = i + 1;
      continue;
    }
    if (seen[o.point]) {
      sum.message = "the observations of point " + std::to_string(o.point) + " are not contiguous";
      return sum;
    }
    seen[o.point] = 1;
    ranges.push_back({o.point, i, i + 1});
  }
  std::vector<int> free_index(n_poses, -1);
  int n_free = 0;
  for (std::size_t i = 0; i < n_poses; ++i)
    if (!p.constant[i]) free_index[i] = n_free++;

  State x{p.R, p.t, p.points};
  double cost = cost_of(p, x);
  sum.initial_cost = sum.final_cost = cost;
  if (!std::isfinite(cost)) {
    sum.message = "a point is behind a camera at the initial state";
    return sum;
  }
  Linearization L;
  L.Hcc.resize(static_cast<std::size_t>(n_free));
  L.gc.resize(static_cast<std::size_t>(n_free));
  L.Hll.resize(p.points.size());
  L.gl.resize(p.points.size());
  L.Hcl.resize(p.observations.size());
  linearize(p, x, free_index, L);
  sum.usable = true;
  sum.message = "no iterations";
  double lambda = kInitialLambda, nu = 2;
  Step step;
  State candidate;
  while (sum.iterations < max_iterations) {
    if (L.max_gradient <= kGradientTolerance) {
      sum.converged = true;
      sum.message = "gradient tolerance reached";
      break;
    }
    if (stop && stop->load(std::memory_order_relaxed)) {
      sum.stopped = true;
      sum.message = "stopped";
      break;
    }
    ++sum.iterations;
    bool accepted = false;
    if (solve_step(p, L, ranges, free_index, lambda, step)) {
      if (step.norm <= kParameterTolerance * (parameter_norm(x) + kParameterTolerance)) {
        sum.converged = true;
        sum.message = "parameter tolerance reached";
        break;
      }
      apply(p, x, step, free_index, candidate);
      const double new_cost = cost_of(p, candidate);
      const double decrease = cost - new_cost;
      if (std::isfinite(new_cost) && step.model_decrease > 0 && decrease > kMinRelativeDecrease * step.model_decrease) {
        const double rho = decrease / step.model_decrease;
        std::swap(x, candidate);
        cost = new_cost;
        ++sum.accepted;
        accepted = true;
        lambda *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
        nu = 2;
        if (decrease <= function_tolerance * (cost + decrease)) {
          sum.converged = true;
          sum.message = "function tolerance reached";
          break;
        }
        linearize(p, x, free_index, L);
      }
    }
    if (!accepted) {
      lambda *= nu;
      nu *= 2;
      if (lambda > kMaxLambda) {
        sum.converged = true;
        sum.message = "no step decreases the cost";
        break;
      }
    }
    sum.message = "iteration limit reached";
  }
  sum.final_cost = cost;
  p.R = std::move(x.R);
  p.t = std::move(x.t);
  p.points = std::move(x.points);
  return sum;
}

}  // namespace qdslam::detail
