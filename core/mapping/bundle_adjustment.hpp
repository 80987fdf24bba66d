// Bundle adjustment of the map (Huber loss on the sigma-normalised pixel residual; our Schur-complement
// Levenberg-Marquardt for up to 64 free poses, Ceres beyond or on request):
// local BA around a new keyframe for local mapping, global BA after two-view initialisation.
// Both write the optimised poses and points back into the Map and prune outlier observations.
#pragma once

#include <atomic>
#include <string>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "core/map/map.hpp"

namespace qdslam {

// kSchur: our Levenberg-Marquardt (schur_solver.hpp) for problems of up to 64 free poses, Ceres
// beyond; kCeres: Ceres always (DENSE_SCHUR up to 40 free poses, sparse Schur beyond).
enum class BaSolver { kSchur, kCeres };

struct BundleAdjustmentOptions {
  int iterations = 10;        // solver iterations (Levenberg-Marquardt)
  double huber_chi2 = 5.991;  // Huber delta = sqrt(huber_chi2); also the outlier threshold on chi2
  bool remove_outliers = true;
  int num_threads = 1;  // Ceres only; 1 keeps the result bit-for-bit deterministic
  BaSolver solver = BaSolver::kSchur;
  // Local BA window: at most this many covisible keyframes (0 = all) sharing at least
  // `window_min_weight` landmarks with the new one are optimised.
  int window_keyframes = 0;
  int window_min_weight = 1;
  // Converged once a step lowers the cost by less than this fraction of it (Ceres' default).
  double function_tolerance = 1e-6;
};

struct BundleAdjustmentReport {
  int keyframes_optimised = 0, keyframes_fixed = 0, landmarks = 0, observations = 0, outliers_removed = 0;
  // RMS of the pixel reprojection error norm over the observations that are inliers after the
  // optimisation, evaluated before and after it (so the two are comparable).
  double initial_rms_px = 0, final_rms_px = 0;
  bool ok = false;
  std::string message;
};

// Local BA around kf: kf and its covisible keyframes (map.covisible(kf, window_keyframes,
// window_min_weight); if none reaches the weight, the best covisible ones) and every landmark they see
// are optimised; other keyframes observing those landmarks are held constant. If none is (young map),
// the oldest local keyframe is held constant instead. Afterwards observations with chi2 > huber_chi2
// or behind the camera are erased, landmarks left with < 2 observations are erased, the moved
// landmarks' appearance and the affected keyframes' covisibility are refreshed. `stop`, when it
// becomes true, ends the optimisation after the current iteration (the result so far is kept).
// Never throws on degenerate input: ok = false and a message.
BundleAdjustmentReport local_bundle_adjustment(Map& map, KeyframeId kf, const PinholeCamera& camera,
                                               const BundleAdjustmentOptions& options = {},
                                               const std::atomic<bool>* stop = nullptr);

// Every keyframe and landmark, the first keyframe held constant (after two-view initialisation,
// and after a loop is closed). `stop` as for local BA.
BundleAdjustmentReport global_bundle_adjustment(Map& map, const PinholeCamera& camera,
                                                const BundleAdjustmentOptions& options = {},
                                                const std::atomic<bool>* stop = nullptr);

namespace detail {

// The BA residual for a pose (angle-axis w, translation t) of T_c_w and a world point:
// r = [fx (X/Z - xn.x), fy (Y/Z - xn.y)] / sigma with (X, Y, Z) = R(w) p_w + t.
// Writes r[2] and, when non-null, row-major d r / d (w, t) (2x6) and d r / d p_w (2x3).
// Returns false when the point is not in front of the camera (Z <= 0).
bool ba_residual(const double* pose, const double* point, double xn_x, double xn_y, double fx, double fy,
                 double sigma, double* residual, double* J_pose, double* J_point);
// The same with R = R(w) given and, when non-null, its right Jacobian Jr(w) (else computed).
bool ba_residual_rotated(const Eigen::Matrix3d& R, const Eigen::Matrix3d* Jr, const double* pose, const double* point,
                         double xn_x, double xn_y, double fx, double fy, double sigma, double* residual,
                         double* J_pose, double* J_point);

}  // namespace detail
}  // namespace qdslam
