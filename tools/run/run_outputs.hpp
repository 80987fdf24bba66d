// What qdslam-run writes: trajectories, the sparse cloud, the summary JSON; and the timing statistics.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "core/map/map.hpp"

namespace qdslam {

// p50 / p95 / p99 / max / mean of a sample (ms), as JSON.
nlohmann::json timing_summary(std::vector<double> samples);
// The intrinsics a run used: width, height, fx, fy, cx, cy, dist (k1 k2 p1 p2 k3).
nlohmann::json intrinsics_json(const CameraIntrinsics& k);
// Keyframe poses of a snapshot, by id (creation order), timestamped with their frames.
Trajectory keyframe_trajectory(const MapSnapshot& map);
// Landmarks as a point cloud (with normals and their observation counts), and written as PLY.
PointCloud sparse_cloud(const MapSnapshot& map);
void write_sparse_ply(const std::string& path, const MapSnapshot& map);

}  // namespace qdslam
