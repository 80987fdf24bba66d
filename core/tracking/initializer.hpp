// Monocular two-view initialisation: homography vs fundamental matrix with model selection
// (score ratio as in ORB-SLAM's paper), pose recovery, triangulation with parallax and
// reprojection checks. Reports why it failed so the tracker can say so and keep trying.
#pragma once

#include <string>
#include <vector>

#include "core/geometry/pose.hpp"
#include "core/tracking/tracking_config.hpp"

namespace qdslam {

struct TwoViewResult {
  bool ok = false;
  std::string reason;                       // why it failed, or which model was chosen
  bool used_homography = false;
  double homography_ratio = 0.0;            // S_H / (S_H + S_F)
  SE3d T_cur_ref = SE3d::Identity();        // |t| = 1
  std::vector<Eigen::Vector3d> points_ref;  // per match (in the reference camera); valid where `good`
  std::vector<char> good;
  int num_good = 0;
  double median_parallax_deg = 0.0;
};

// xn_ref / xn_cur: undistorted normalised coordinates of the matched keypoints (same length);
// sigma: per-match level scale (pixels); f: focal length (px) to express thresholds in pixels.
TwoViewResult initialize_two_view(const std::vector<Eigen::Vector2d>& xn_ref, const std::vector<Eigen::Vector2d>& xn_cur,
                                  const std::vector<double>& sigma, double fx, double fy, const TrackingConfig& config);

}  // namespace qdslam
