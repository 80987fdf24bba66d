// qdslam-eval points: how close a reconstructed cloud lies to sparse reference points (the
// structure-from-motion points of a real data set, which has no surface to compare with).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <optional>
#include <unordered_map>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/eval/error_stats.hpp"
#include "core/eval/eval_input.hpp"
#include "core/io/tum.hpp"

namespace qdslam {
namespace {

// Nearest cloud point within a radius, on a hash grid of that cell size (27 cells per query).
class RadiusGrid {
 public:
  RadiusGrid(const std::vector<Eigen::Vector3d>& points, double radius) : points_(points), cell_(radius) {
    for (std::size_t i = 0; i < points.size(); ++i) cells_[key(points[i])].push_back(static_cast<std::uint32_t>(i));
  }
  // Distance to the nearest point within the radius, or a negative value.
  double nearest(const Eigen::Vector3d& q) const {
    const Eigen::Vector3i c = cell_of(q);
    double best = cell_ * cell_;
    bool found = false;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const auto it = cells_.find(pack(c + Eigen::Vector3i(dx, dy, dz)));
          if (it == cells_.end()) continue;
          for (std::uint32_t i : it->second) {
            const double d2 = (points_[i] - q).squaredNorm();
            if (d2 <= best) {
              best = d2;
              found = true;
            }
          }
        }
    return found ? std::sqrt(best) : -1.0;
  }

 private:
  Eigen::Vector3i cell_of(const Eigen::Vector3d& p) const {
    return {static_cast<int>(std::floor(p.x() / cell_)), static_cast<int>(std::floor(p.y() / cell_)),
            static_cast<int>(std::floor(p.z() / cell_))};
  }
  static std::uint64_t pack(const Eigen::Vector3i& c) {
    auto u = [](int v) { return static_cast<std::uint64_t>(static_cast<std::uint32_t>(v + (1 << 20)) & 0x1fffffu); };
    return (u(c.x()) << 42) | (u(c.y()) << 21) | u(c.z());
  }
  std::uint64_t key(const Eigen::Vector3d& p) const { return pack(cell_of(p)); }

  const std::vector<Eigen::Vector3d>& points_;
  double cell_;
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> cells_;
};

}  // namespace

void run_points(const PointsCommand& c) {
  const PointCloud cloud = load_cloud(c.cloud);
  const PointCloud reference = load_cloud(c.points);
  if (cloud.empty()) throw InputError("the cloud '" + c.cloud + "' has no points");
  if (reference.empty()) throw InputError("the reference '" + c.points + "' has no points");
  const Sim3 T = c.transform.empty() ? Sim3{} : read_sim3_matrix(c.transform);
  std::vector<Eigen::Vector3d> moved;
  moved.reserve(cloud.size());
  for (const auto& p : cloud.points)
    if (p.allFinite()) moved.push_back(T * p.cast<double>());

  // The scene's depth in reference units: the median depth of the reference points in the camera
  // of the nearest pose (points behind it are skipped).
  std::optional<double> median_depth;
  if (!c.poses.empty()) {
    const Trajectory poses = read_tum(c.poses);
    if (poses.empty()) throw IoError(c.poses + ": no pose");
    std::vector<double> depths;
    for (const auto& p : reference.points) {
      const Eigen::Vector3d q = p.cast<double>();
      const StampedPose* best = nullptr;
      double bd = 0.0;
      for (const StampedPose& s : poses) {
        const double d = (s.T_w_c.translation() - q).squaredNorm();
        if (!best || d < bd) {
          best = &s;
          bd = d;
        }
      }
      const double z = (best->T_w_c.inverse() * q).z();
      if (z > 0.0) depths.push_back(z);
    }
    if (!depths.empty()) {
      std::sort(depths.begin(), depths.end());
      median_depth = percentile_sorted(depths, 50.0);
    }
  }
  const double radius = c.overlap_distance ? *c.overlap_distance
                        : median_depth     ? 0.05 * *median_depth
                                           : throw InputError("give --overlap-distance or --poses (for 5 % of the median depth)");
  if (!(radius > 0.0)) throw InputError("--overlap-distance must be positive");
  const RadiusGrid grid(moved, radius);
  std::vector<double> d;
  for (const auto& p : reference.points) {
    const double n = grid.nearest(p.cast<double>());
    if (n >= 0.0) d.push_back(n);
  }
  if (d.empty())
    throw InputError("no reference point lies within " + std::to_string(radius) +
                     " of the cloud (a wrong --transform, or --overlap-distance too small?)");
  std::sort(d.begin(), d.end());
  const ErrorStats stats = compute_error_stats(d);
  const double rmse = stats.rmse, median = stats.median, p85 = percentile_sorted(d, 85.0);
  auto pct = [&](double v) { return median_depth ? 100.0 * v / *median_depth : 0.0; };
  std::printf("qdslam-eval points\n  cloud       %s: %zu points\n  reference   %s: %zu points, %zu within %.6g of the cloud (%.1f %%)\n",
              c.cloud.c_str(), moved.size(), c.points.c_str(), reference.size(), d.size(), radius,
              100.0 * static_cast<double>(d.size()) / static_cast<double>(reference.size()));
  if (median_depth) std::printf("  median depth of the reference points %.6g\n", *median_depth);
  std::printf("  distance of those reference points to the nearest cloud point: median %.6g  p85 %.6g  rmse %.6g",
              median, p85, rmse);
  if (median_depth) std::printf("  (median %.3f %%, p85 %.3f %% of the median depth)", pct(median), pct(p85));
  std::printf("\n");
  if (!c.json.empty()) {
    nlohmann::json j = {{"cloud", c.cloud},
                        {"cloud_points", moved.size()},
                        {"reference", c.points},
                        {"reference_points", reference.size()},
                        {"overlap_distance", radius},
                        {"overlapping", d.size()},
                        {"median", median},
                        {"p85", p85},
                        {"rmse", rmse}};
    if (median_depth) {
      j["median_depth"] = *median_depth;
      j["median_percent_of_depth"] = pct(median);
      j["p85_percent_of_depth"] = pct(p85);
    }
    write_json_file(c.json, j);
  }
}

}  // namespace qdslam
