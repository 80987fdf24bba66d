// Output writers of qdslam-run (see run_outputs.hpp).
#include "run_outputs.hpp"

#include <algorithm>
#include <numeric>

#include "core/io/ply.hpp"

namespace qdslam {

nlohmann::json intrinsics_json(const CameraIntrinsics& k) {
  return {{"width", k.width}, {"height", k.height}, {"fx", k.fx},    {"fy", k.fy},
          {"cx", k.cx},       {"cy", k.cy},         {"dist", k.dist}};
}

nlohmann::json timing_summary(std::vector<double> s) {
  nlohmann::json j;
  j["count"] = s.size();
  if (s.empty()) return j;
  std::sort(s.begin(), s.end());
  auto pct = [&](double p) { return s[std::min(s.size() - 1, static_cast<size_t>(p * (s.size() - 1) + 0.5))]; };
  j["p50_ms"] = pct(0.50);
  j["p95_ms"] = pct(0.95);
  j["p99_ms"] = pct(0.99);
  j["max_ms"] = s.back();
  j["mean_ms"] = std::accumulate(s.begin(), s.end(), 0.0) / static_cast<double>(s.size());
  return j;
}

Trajectory keyframe_trajectory(const MapSnapshot& map) {
  Trajectory t;
  for (KeyframeId id : map.keyframe_order) {
    const auto* kf = map.keyframe(id);
    t.push_back({kf->frame->timestamp, kf->T_w_c});
  }
  std::sort(t.begin(), t.end(), [](const auto& a, const auto& b) { return a.timestamp < b.timestamp; });
  return t;
}

PointCloud sparse_cloud(const MapSnapshot& map) {
  PointCloud cloud;
  ScalarField obs{"observations", {}};
  std::vector<LandmarkId> ids;
  for (const auto& [id, lm] : map.landmarks) ids.push_back(id);
  std::sort(ids.begin(), ids.end());
  for (LandmarkId id : ids) {
    const auto& lm = map.landmarks.at(id);
    cloud.points.push_back(lm.p_w.cast<float>());
    cloud.normals.push_back(lm.normal.cast<float>());
    obs.values.push_back(static_cast<float>(lm.observations));
  }
  cloud.scalars.push_back(std::move(obs));
  return cloud;
}

void write_sparse_ply(const std::string& path, const MapSnapshot& map) {
  write_ply(path, sparse_cloud(map), PlyFormat::kBinary);
}

}  // namespace qdslam
