// The similarity between two keyframes' cameras from matched landmarks: RANSAC over minimal
// three-point Umeyama fits, inliers judged by the reprojection error in both images. Monocular
// maps drift in scale as well as in pose, so a loop is a Sim3, not a rigid motion.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/geometry/pose.hpp"

namespace qdslam {

// One matched pair: the landmark of camera 1's keypoint and that of camera 2's keypoint, each in
// its own camera's coordinates, with the keypoints' undistorted normalised positions and the
// squared pixel sigma of their pyramid levels.
struct Sim3Pair {
  Eigen::Vector3d p1, p2;
  Eigen::Vector2d xn1, xn2;
  double sigma2_1 = 1.0, sigma2_2 = 1.0;
};

struct Sim3Options {
  int iterations = 200;
  int min_inliers = 20;
  double chi2 = 9.21;  // per-image squared reprojection error bound, in units of sigma2 (2 dof, 99 %)
  double fx = 1.0, fy = 1.0;
  unsigned seed = 7;
};

struct Sim3Result {
  bool ok = false;
  Sim3 S12;                  // p1 = S12 * p2: camera 2 into camera 1
  std::vector<int> inliers;  // indices into the pairs
};

// Both reprojections of pair i under S12 are within chi2 * sigma2 of their keypoints.
bool sim3_inlier(const Sim3& S12, const Sim3Pair& pair, double fx, double fy, double chi2);

// Deterministic for the same pairs and options. ok when the best hypothesis, refitted on its
// inliers, keeps at least min_inliers of them.
Sim3Result estimate_sim3(const std::vector<Sim3Pair>& pairs, const Sim3Options& options);

}  // namespace qdslam
