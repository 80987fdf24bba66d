// Guided and keyframe matching (see search.hpp).
#include "core/tracking/search.hpp"

#include <cmath>
#include <limits>

#include "core/features/matching.hpp"

namespace qdslam {

int search_by_projection(const FrameData& frame, const PinholeCamera& camera, const SE3d& T_c_w,
                         const std::vector<SearchCandidate>& candidates, const ProjectionSearchOptions& options,
                         std::vector<LandmarkId>& matches) {
  const int levels = static_cast<int>(frame.level_scales.size());
  const double log_scale = std::log(frame.level_ratio());
  const Eigen::Vector3d center = T_c_w.inverse().translation();
  std::vector<int> best_dist(frame.size(), std::numeric_limits<int>::max());
  for (size_t k = 0; k < frame.size(); ++k)
    if (matches[k] != kNoId) best_dist[k] = -1;  // already taken before this search
  std::vector<std::pair<int, int>> proposals;  // (keypoint, candidate)
  std::vector<int> near;
  proposals.reserve(candidates.size());

  for (size_t c = 0; c < candidates.size(); ++c) {
    const auto& lm = *candidates[c].landmark;
    if (lm.descriptor.empty()) continue;
    const Eigen::Vector3d p_c = T_c_w * lm.p_w;
    const auto px = camera.project(p_c);
    if (!px || !camera.in_image(*px)) continue;
    int level = candidates[c].level_hint;
    double view_cos = 1.0;
    if (options.view_checks) {
      const Eigen::Vector3d ray = lm.p_w - center;
      const double dist = ray.norm();
      if (lm.max_distance > 0 && (dist < 0.8 * lm.min_distance || dist > 1.2 * lm.max_distance)) continue;
      view_cos = ray.dot(lm.normal) / dist;
      if (view_cos < 0.5) continue;
      if (level < 0 && lm.max_distance > 0) {
        level = static_cast<int>(std::ceil(std::log(lm.max_distance / dist) / log_scale));
      }
    }
    int min_level = 0, max_level = levels - 1;
    double radius = options.radius_px;
    if (level >= 0) {
      level = std::clamp(level, 0, levels - 1);
      min_level = std::max(0, level - 1);
      max_level = std::min(levels - 1, level + 1);
      radius *= frame.level_scales[static_cast<size_t>(level)];
    }
    if (view_cos < 0.998) radius *= 1.25;  // oblique views move more per unit of pose error
    frame.grid.query({static_cast<float>(px->x()), static_cast<float>(px->y())}, static_cast<float>(radius), min_level,
                     max_level, near);
    int best = std::numeric_limits<int>::max(), second = best, best_k = -1, best_level = -1, second_level = -1;
    for (int k : near) {
      if (best_dist[static_cast<size_t>(k)] < 0) continue;
      if (!std::isfinite(frame.normalized[static_cast<size_t>(k)].x())) continue;
      const int d = orb_distance(lm.descriptor.ptr<std::uint8_t>(), frame.descriptors.ptr<std::uint8_t>(k));
      const int kl = frame.keypoints[static_cast<size_t>(k)].octave;
      if (d < best) {
        second = best;
        second_level = best_level;
        best = d;
        best_k = k;
        best_level = kl;
      } else if (d < second) {
        second = d;
        second_level = kl;
      }
    }
    if (best_k < 0 || best > options.max_distance) continue;
    if (best_level == second_level && best > options.ratio * second) continue;
    if (best < best_dist[static_cast<size_t>(best_k)]) {
      best_dist[static_cast<size_t>(best_k)] = best;
      proposals.push_back({best_k, static_cast<int>(c)});
    }
  }
  // A keypoint proposed several times keeps the landmark with the smallest distance (the last
  // accepted proposal, since proposals only replace on a strictly better distance).
  std::vector<int> winner(frame.size(), -1);
  for (const auto& [k, c] : proposals) winner[static_cast<size_t>(k)] = c;
  std::vector<std::pair<int, int>> accepted;
  for (size_t k = 0; k < frame.size(); ++k)
    if (winner[k] >= 0) accepted.push_back({static_cast<int>(k), winner[k]});

  int added = 0;
  for (const auto& [k, c] : accepted) {
    matches[static_cast<size_t>(k)] = candidates[static_cast<size_t>(c)].landmark->id;
    ++added;
  }
  return added;
}

int search_keyframe(const FrameData& frame, const MapSnapshot::KeyframeView& keyframe, const MapSnapshot& map,
                    double ratio, std::vector<LandmarkId>& matches) {
  const FrameData& kf = *keyframe.frame;
  std::vector<int> kf_index;
  for (size_t i = 0; i < keyframe.landmarks.size(); ++i)
    if (keyframe.landmarks[i] != kNoId && map.landmark(keyframe.landmarks[i])) kf_index.push_back(static_cast<int>(i));
  if (kf_index.empty() || frame.size() == 0) return 0;
  cv::Mat train(static_cast<int>(kf_index.size()), 32, CV_8U);
  std::vector<cv::KeyPoint> train_kps;
  for (size_t j = 0; j < kf_index.size(); ++j) {
    kf.descriptors.row(kf_index[j]).copyTo(train.row(static_cast<int>(j)));
    train_kps.push_back(kf.keypoints[static_cast<size_t>(kf_index[j])]);
  }
  MatchOptions mo;
  mo.ratio = ratio;
  mo.max_distance = 64;
  const auto ms = match_brute_force(frame.keypoints, frame.descriptors, train_kps, train, mo);
  int n = 0;
  for (const auto& m : ms) {
    if (matches[static_cast<size_t>(m.query)] != kNoId) continue;
    if (!std::isfinite(frame.normalized[static_cast<size_t>(m.query)].x())) continue;
    matches[static_cast<size_t>(m.query)] = keyframe.landmarks[static_cast<size_t>(kf_index[static_cast<size_t>(m.train)])];
    ++n;
  }
  return n;
}

}  // namespace qdslam
