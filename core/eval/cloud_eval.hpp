// Accuracy and completeness of a reconstructed cloud against a reference surface mesh: optional
// ICP alignment, point-to-surface distance statistics (the paper's RMSE, 85th percentile and
// cumulative histogram) and coverage of the surface by the cloud.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/eval/error_stats.hpp"
#include "core/eval/icp.hpp"
#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam {

enum class CloudAlignment { kNone, kIcp };

// "none" / "icp"; parse throws ConfigError naming the value and the allowed ones.
std::string to_string(CloudAlignment a);
CloudAlignment parse_cloud_alignment(const std::string& name);

// The mesh's per-vertex field giving how far a vertex of the surface moves during the recording
// (qdslam-synth's clinical breathing: the amplitude along the normal, mesh units).
inline constexpr const char* kSurfaceMotionField = "breathing_mm";

struct CoverageOptions {
  double distance = 1.0;  // a surface sample is covered when a cloud point is within this distance
  int min_views = 0;      // > 0: only triangles whose three vertices have "views" >= min_views
  // Set: only triangles none of whose vertices moves more than this (kSurfaceMotionField).
  std::optional<double> max_motion;
  std::size_t samples = 200000;
  std::uint64_t seed = 1;  // fixed: the same inputs give the same coverage on every run
};

struct CoverageResult {
  double distance = 0.0;
  int min_views = 0;
  std::optional<double> max_motion;
  std::size_t eligible_triangles = 0;
  double eligible_area = 0.0;  // mesh units²
  double total_area = 0.0;
  std::size_t samples = 0;
  std::size_t covered = 0;
  double fraction = 0.0;  // covered / samples
};

// Samples the (eligible) surface area-uniformly and tests each sample against a uniform hash grid of
// the points with cell size `distance`. Throws InputError when min_views > 0 and the mesh has no
// per-vertex "views" field, when max_motion is set and it has no kSurfaceMotionField, when no
// triangle is eligible, and ConfigError for distance <= 0, samples == 0 or max_motion < 0.
CoverageResult surface_coverage(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& points,
                                const CoverageOptions& options);
// The mesh's kSurfaceMotionField (InputError naming it when absent or of the wrong size), and the
// largest motion of a triangle's vertices.
const ScalarField* mesh_motion_field(const TriangleMesh& mesh);
double triangle_motion(const ScalarField& motion, const Eigen::Vector3i& face);

struct CloudEvalOptions {
  CloudAlignment alignment = CloudAlignment::kIcp;
  Sim3 initial;  // cloud -> mesh; identity, Horn from landmarks, or a given matrix
  IcpOptions icp;
  std::optional<double> threshold;          // mesh units; default 1 % of the mesh box diagonal
  std::optional<double> coverage_distance;  // default: the threshold
  int min_views = 0;
  // Set: the static surface only. A point whose closest surface point lies on a triangle with a
  // vertex moving more than this (kSurfaceMotionField: the breathing abdominal wall) is left out of
  // the distance statistics, and coverage counts the triangles within it: a rigid reconstruction is
  // judged on the tissue that held still, as the ground truth describes it at rest.
  std::optional<double> max_surface_motion;
  std::size_t coverage_samples = 200000;
  std::uint64_t coverage_seed = 1;
};

struct CloudEvalResult {
  CloudEvalOptions options;
  std::size_t input_points = 0;
  // Points with a NaN or infinite coordinate are dropped (and counted here) rather than failing the
  // run: reconstructions mark invalid depth that way, and one bad point says nothing of the rest.
  std::size_t dropped_non_finite = 0;
  std::size_t mesh_vertices = 0;
  std::size_t mesh_triangles = 0;
  double mesh_bbox_diagonal = 0.0;

  CloudAlignment alignment = CloudAlignment::kIcp;
  Sim3 initial;
  std::optional<IcpResult> icp;
  Sim3 transform;  // the one applied: the ICP result, or `initial`

  ErrorStats distance;          // point-to-surface, over the aligned finite points
  double p85 = 0.0;             // 85th percentile of the distances
  double rmse_below_p85 = 0.0;  // RMSE of the points at or below p85 (the paper's inlier RMSE)
  double threshold = 0.0;
  double fraction_within = 0.0;  // share of points with distance <= threshold
  std::size_t moving_points = 0;  // left out by max_surface_motion (not in the per-point arrays)
  CoverageResult coverage;

  // Per evaluated point (input order, non-finite ones skipped).
  std::vector<std::size_t> source_index;  // index in the input cloud
  std::vector<Eigen::Vector3d> aligned_points;
  std::vector<double> distances;
};

// Throws InputError "cloud is empty" for an empty cloud (or one without a finite point), InputError
// for a mesh without triangles (or without kSurfaceMotionField when max_surface_motion is set; or
// every point on moving surface), ConfigError for a non-positive threshold or coverage distance.
CloudEvalResult evaluate_cloud(const PointCloud& cloud, const TriangleMesh& mesh, const CloudEvalOptions& options = {});

// Every summary figure, the alignment (initial, ICP, final) and the options; no per-point arrays.
void to_json(nlohmann::json& j, const CloudEvalResult& r);
void to_json(nlohmann::json& j, const CoverageResult& c);

}  // namespace qdslam
