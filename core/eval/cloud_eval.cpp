// Cloud-to-mesh evaluation: alignment, distance statistics and coverage (see cloud_eval.hpp).
#include "core/eval/cloud_eval.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/eval/alignment.hpp"
#include "core/eval/mesh_distance.hpp"

namespace qdslam {

std::string to_string(CloudAlignment a) { return a == CloudAlignment::kIcp ? "icp" : "none"; }

CloudAlignment parse_cloud_alignment(const std::string& name) {
  if (name == "icp") return CloudAlignment::kIcp;
  if (name == "none") return CloudAlignment::kNone;
  throw ConfigError("align = '" + name + "': allowed values are none, icp");
}

CloudEvalResult evaluate_cloud(const PointCloud& cloud, const TriangleMesh& mesh, const CloudEvalOptions& options) {
  if (cloud.empty()) throw InputError("cloud is empty");
  CloudEvalResult r;
  r.options = options;
  r.input_points = cloud.size();
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (!cloud.points[i].allFinite()) continue;
    points.push_back(cloud.points[i].cast<double>());
    r.source_index.push_back(i);
  }
  r.dropped_non_finite = cloud.size() - points.size();
  if (points.empty())
    throw InputError("cloud is empty: all " + std::to_string(cloud.size()) + " points have non-finite coordinates");
  if (r.dropped_non_finite > 0) log().warn("dropped {} cloud points with non-finite coordinates", r.dropped_non_finite);

  const ScalarField* motion = options.max_surface_motion ? mesh_motion_field(mesh) : nullptr;
  if (motion && !(*options.max_surface_motion >= 0.0))
    throw ConfigError("max_surface_motion = " + std::to_string(*options.max_surface_motion) +
                      ": must be >= 0 (mesh units)");
  const MeshDistance surface(mesh);
  r.mesh_vertices = mesh.vertices.size();
  r.mesh_triangles = mesh.faces.size();
  r.mesh_bbox_diagonal = mesh_bbox_diagonal(mesh);
  r.threshold = options.threshold.value_or(0.01 * r.mesh_bbox_diagonal);
  if (!(r.threshold > 0.0) || !std::isfinite(r.threshold))
    throw ConfigError("threshold = " + std::to_string(r.threshold) + ": must be > 0 (mesh units)");

  r.alignment = options.alignment;
  r.initial = options.initial;
  r.transform = options.initial;
  if (options.alignment == CloudAlignment::kIcp) {
    r.icp = icp_to_mesh(points, surface, options.initial, options.icp);
    r.transform = r.icp->transform;
  }

  r.aligned_points.resize(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) r.aligned_points[i] = r.transform * points[i];
  const std::vector<MeshPoint> closest = surface.closest_all(r.aligned_points);
  r.distances.resize(closest.size());
  for (std::size_t i = 0; i < closest.size(); ++i) r.distances[i] = closest[i].distance;
  if (motion) {
    // The points of the moving surface leave all three per-point arrays together.
    std::size_t kept = 0;
    for (std::size_t i = 0; i < closest.size(); ++i) {
      const Eigen::Vector3i& face = mesh.faces[static_cast<std::size_t>(closest[i].face)];
      if (triangle_motion(*motion, face) > *options.max_surface_motion) continue;
      r.source_index[kept] = r.source_index[i];
      r.aligned_points[kept] = r.aligned_points[i];
      r.distances[kept] = r.distances[i];
      ++kept;
    }
    r.moving_points = closest.size() - kept;
    r.source_index.resize(kept);
    r.aligned_points.resize(kept);
    r.distances.resize(kept);
    if (kept == 0)
      throw InputError("every point of the cloud lies on surface moving more than " +
                       std::to_string(*options.max_surface_motion) + " (max_surface_motion)");
  }

  r.distance = compute_error_stats(r.distances);
  std::vector<double> sorted = r.distances;
  std::sort(sorted.begin(), sorted.end());
  r.p85 = percentile_sorted(sorted, 85.0);
  double sum_sq = 0.0;
  std::size_t below = 0;
  for (double d : sorted) {
    if (d > r.p85) break;
    sum_sq += d * d;
    ++below;
  }
  r.rmse_below_p85 = below > 0 ? std::sqrt(sum_sq / static_cast<double>(below)) : 0.0;
  const auto within =
      static_cast<std::size_t>(std::upper_bound(sorted.begin(), sorted.end(), r.threshold) - sorted.begin());
  r.fraction_within = static_cast<double>(within) / static_cast<double>(sorted.size());

  CoverageOptions cov;
  cov.distance = options.coverage_distance.value_or(r.threshold);
  cov.min_views = options.min_views;
  cov.max_motion = options.max_surface_motion;
  cov.samples = options.coverage_samples;
  cov.seed = options.coverage_seed;
  r.coverage = surface_coverage(mesh, r.aligned_points, cov);
  return r;
}

void to_json(nlohmann::json& j, const CloudEvalResult& r) {
  nlohmann::json alignment{{"method", to_string(r.alignment)}, {"initial", r.initial}, {"final", r.transform}};
  alignment["icp"] = r.icp ? nlohmann::json(*r.icp) : nlohmann::json();
  const IcpOptions& icp = r.options.icp;
  j = nlohmann::json{
      {"options",
       {{"alignment", to_string(r.options.alignment)},
        {"icp_max_iterations", icp.max_iterations},
        {"icp_relative_tolerance", icp.relative_tolerance},
        {"icp_inlier_fraction", icp.inlier_fraction},
        {"icp_estimate_scale", icp.estimate_scale},
        {"icp_max_points", icp.max_points},
        {"threshold", r.options.threshold ? nlohmann::json(*r.options.threshold) : nlohmann::json()},
        {"coverage_distance",
         r.options.coverage_distance ? nlohmann::json(*r.options.coverage_distance) : nlohmann::json()},
        {"min_views", r.options.min_views},
        {"max_surface_motion",
         r.options.max_surface_motion ? nlohmann::json(*r.options.max_surface_motion) : nlohmann::json()},
        {"coverage_samples", r.options.coverage_samples},
        {"coverage_seed", r.options.coverage_seed}}},
      {"cloud",
       {{"input_points", r.input_points},
        {"dropped_non_finite", r.dropped_non_finite},
        {"evaluated_points", r.distances.size()},
        {"moving_points", r.moving_points}}},
      {"mesh",
       {{"vertices", r.mesh_vertices},
        {"triangles", r.mesh_triangles},
        {"bbox_diagonal", r.mesh_bbox_diagonal},
        {"area", r.coverage.total_area}}},
      {"alignment", alignment},
      {"distance", r.distance},
      {"p85", r.p85},
      {"rmse_below_p85", r.rmse_below_p85},
      {"threshold", r.threshold},
      {"fraction_within_threshold", r.fraction_within},
      {"coverage", r.coverage},
  };
}

}  // namespace qdslam
