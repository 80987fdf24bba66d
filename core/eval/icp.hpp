// Iterative closest point with scale: refines a Sim3 that maps a point cloud onto a mesh surface,
// alternating exact closest points on the mesh (BVH) and a Umeyama fit on the trimmed pairs,
// with Anderson acceleration of the iterates.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/eval/mesh_distance.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam {

struct IcpOptions {
  int max_iterations = 50;
  double relative_tolerance = 1e-7;  // stop when |Δ rms| < tol · rms
  // Trimmed ICP: each iteration fits only the closest `inlier_fraction` of the pairs. A fraction
  // (rather than a distance) works in any unit and for any initial error, and 0.9 leaves out the
  // ~10 % of points a reconstruction typically has off the reference surface (unseen or
  // deforming regions, outliers) without biasing a well-aligned cloud.
  double inlier_fraction = 0.9;
  bool estimate_scale = true;  // Sim3; false = rigid
  // The fit uses an evenly strided subset of at most this many points: a Sim3 has 7 unknowns, and
  // 50k pairs pin it down far below any surface error (σ/√50000 ≈ 0.5 % of the noise) while
  // keeping 50 passes over a 100k-triangle mesh to about a second.
  std::size_t max_points = 50000;
  // Anderson acceleration memory (past steps combined); 0 = plain ICP. See icp.cpp.
  int anderson_depth = 6;
};

struct IcpResult {
  Sim3 transform;          // final cloud -> mesh similarity
  int iterations = 0;      // closest-point passes made
  bool converged = false;  // relative-change criterion met (false: hit max_iterations)
  std::size_t points_used = 0;
  std::vector<double> rms_history;  // inlier RMS of each pass, before its update
};

// Throws ConfigError for options out of range (names the option), InputError for fewer than 3
// points or when the inliers become degenerate (e.g. all on a line).
IcpResult icp_to_mesh(const std::vector<Eigen::Vector3d>& cloud, const MeshDistance& mesh, const Sim3& initial,
                      const IcpOptions& options = {});

void to_json(nlohmann::json& j, const IcpResult& r);

}  // namespace qdslam
