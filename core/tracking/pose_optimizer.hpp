// Robust pose-only optimisation for tracking: refines T_c_w against known 3D points by
// Levenberg-Marquardt on SE(3) with Huber weights, reclassifying inliers between rounds.
// Runs every frame, so it is self-contained (no Ceres) and allocation-light.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/geometry/pose.hpp"

namespace qdslam {

// One 2D-3D correspondence: a world point and the undistorted normalised coordinates (x/z, y/z) of
// the keypoint that matched it; sigma is the keypoint's pyramid level scale (pixels).
struct PoseObservation {
  Eigen::Vector3d p_w = Eigen::Vector3d::Zero();
  Eigen::Vector2d xn = Eigen::Vector2d::Zero();
  double sigma = 1.0;
};

struct PoseOptimizerOptions {
  int rounds = 4;                 // optimise / reclassify rounds
  int iterations_per_round = 10;  // LM iterations per round (a round stops earlier once converged)
  double chi2_threshold = 5.991;  // chi-square (2 dof, 95%) on the sigma-normalised pixel residual
  bool robust = true;             // Huber weights, delta = sqrt(chi2_threshold), in all but the last round
  int min_inliers = 10;           // ok needs at least this many inliers at the end
};

struct PoseOptimizationResult {
  SE3d T_c_w = SE3d::Identity();
  std::vector<char> inlier;  // per observation, 1 = inlier at the final pose
  int inliers = 0;
  double final_rms_px = 0;   // RMS of the pixel reprojection error norm over the final inliers
  bool ok = false;
};

// Residual in pixels: r = [fx (X/Z - xn.x), fy (Y/Z - xn.y)] / sigma with (X, Y, Z) = T_c_w * p_w.
// Observations with a non-finite point / measurement or a non-positive sigma are never used and come
// back as outliers. ok = false (and the initial pose returned, or identity if it is not finite) for a
// non-finite pose or focal length, or fewer than 3 usable observations.
PoseOptimizationResult optimize_pose(const SE3d& T_c_w_initial, const std::vector<PoseObservation>& obs, double fx,
                                     double fy, const PoseOptimizerOptions& options = {});

// The nearest rigid transform: the rotation block projected onto SO(3) (SVD), translation kept.
// Tracking composes poses every frame (velocity x last pose, and the velocity itself from a pose and
// an inverse that assumes an orthonormal rotation); without this, rounding errors in the rotation
// block grow by a factor of about 2-3 per frame and wreck tracking after some 40 frames.
SE3d orthonormalized(const SE3d& T);

namespace detail {

using Vector6d = Eigen::Matrix<double, 6, 1>;

// Exponential maps; tangent xi = (v, w): translation part first, rotation part second.
Eigen::Matrix3d so3_exp(const Eigen::Vector3d& w);
SE3d se3_exp(const Vector6d& xi);

// Sigma-normalised pixel residual for a camera point p_c (p_c.z() must be non-zero).
Eigen::Vector2d pose_residual(const Eigen::Vector3d& p_c, const Eigen::Vector2d& xn, double fx, double fy,
                              double sigma);
// d residual / d xi for the left perturbation T_c_w <- exp(xi) * T_c_w, evaluated at p_c = T_c_w * p_w.
Eigen::Matrix<double, 2, 6> pose_jacobian(const Eigen::Vector3d& p_c, double fx, double fy, double sigma);

}  // namespace detail
}  // namespace qdslam
