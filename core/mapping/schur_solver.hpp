// Levenberg-Marquardt for small bundle adjustment problems (a local BA window: tens of poses,
// thousands of points): the reprojection residuals and their Jacobians written out, the points
// eliminated by the Schur complement and the pose system solved densely. It does what Ceres'
// DENSE_SCHUR does for these problems, without the generic machinery around each residual
// (a virtual cost function, its safety checks, Jacobian scaling and block bookkeeping per
// evaluation), which is where most of local mapping's time went.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

namespace qdslam::detail {

struct SchurProblem {
  // Camera poses T_c_w (x_c = R x_w + t); constant poses are not moved.
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t;
  std::vector<char> constant;
  std::vector<Eigen::Vector3d> points;
  struct Observation {
    std::uint32_t pose = 0, point = 0;
    Eigen::Vector2d xn = Eigen::Vector2d::Zero();  // normalised image coordinates of the keypoint
    double ax = 1, ay = 1;                         // fx / sigma, fy / sigma: residuals in sigma units
  };
  // Grouped by point: the observations of one point are contiguous.
  std::vector<Observation> observations;
  double huber_delta = 1;  // Huber loss on the residual norm
};

struct SchurSummary {
  int iterations = 0;  // steps tried, accepted or not (as Ceres counts them)
  int accepted = 0;
  double initial_cost = 0, final_cost = 0;  // 1/2 sum rho(|r|^2), Ceres' convention
  bool converged = false, stopped = false, usable = false;
  std::string message;
};

// Minimises the robust reprojection cost over the non-constant poses and every point, in place.
// Stops after `max_iterations` steps, on convergence (relative cost change below
// `function_tolerance`, a step below 1e-8 of the parameters, a vanishing gradient — Ceres'
// default tolerances and its rule), or once `stop` is true. A step that puts a point behind a
// camera is rejected, as Ceres rejects a failed evaluation. Deterministic; single-threaded.
SchurSummary solve_schur(SchurProblem& problem, int max_iterations, const std::atomic<bool>* stop = nullptr,
                         double function_tolerance = 1e-6);

}  // namespace qdslam::detail
