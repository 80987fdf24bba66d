// Guided and keyframe matching (see search.hpp).
#include "core/tracking/search.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cmath>
#include <limits>

#include "core/base/stage_clock.hpp"
#include "core/features/matching.hpp"

namespace qdslam {

// Candidates per task of the projection search: a few tens of microseconds of work each.
constexpr std::size_t kSearchGrain = 128;

namespace {

// One candidate's best keypoint within its window (keypoint -1: none that passes).
struct Proposal {
  int keypoint = -1;
  int distance = 0;
};

}  // namespace

int search_by_projection(const FrameData& frame, const PinholeCamera& camera, const SE3d& T_c_w,
                         const std::vector<SearchCandidate>& candidates, const ProjectionSearchOptions& options,
                         std::vector<LandmarkId>& matches, std::vector<char>* in_image, double* other_threads_ms) {
  const int levels = static_cast<int>(frame.level_scales.size());
  const double log_scale = std::log(frame.level_ratio());
  const Eigen::Vector3d center = T_c_w.inverse().translation();
  std::vector<char> taken(frame.size(), 0);  // matched before this search
  for (size_t k = 0; k < frame.size(); ++k) taken[k] = matches[k] != kNoId;
  if (in_image) in_image->assign(candidates.size(), 0);

  auto propose = [&](std::size_t c, std::vector<int>& near) -> Proposal {
    const auto& lm = *candidates[c].landmark;
    const Eigen::Vector3d p_c = T_c_w * lm.p_w;
    const auto px = camera.project(p_c);
    if (!px || !camera.in_image(*px)) return {};
    if (in_image) (*in_image)[c] = 1;
    if (lm.descriptor.empty()) return {};
    int level = candidates[c].level_hint;
    double view_cos = 1.0;
    if (options.view_checks) {
      const Eigen::Vector3d ray = lm.p_w - center;
      const double dist = ray.norm();
      if (lm.max_distance > 0 && (dist < 0.8 * lm.min_distance || dist > 1.2 * lm.max_distance)) return {};
      view_cos = ray.dot(lm.normal) / dist;
      if (view_cos < 0.5) return {};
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
      if (taken[static_cast<size_t>(k)]) continue;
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
    if (best_k < 0 || best > options.max_distance) return {};
    if (best_level == second_level && best > options.ratio * second) return {};
    return {best_k, best};
  };
  // A candidate's best keypoint depends on the keypoints taken before the search alone, so the
  // candidates are searched in parallel; their claims are then settled in candidate order, as one
  // loop over them would (the same matches whatever ran where).
  std::vector<Proposal> best(candidates.size());
  OtherThreadsCpu helpers;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, candidates.size(), kSearchGrain), [&](const auto& r) {
    helpers.run([&] {
      std::vector<int> near;
      for (std::size_t c = r.begin(); c != r.end(); ++c) best[c] = propose(c, near);
    });
  });
  if (other_threads_ms) *other_threads_ms += helpers.ms();
  std::vector<int> best_dist(frame.size(), std::numeric_limits<int>::max());
  std::vector<std::pair<int, int>> proposals;  // (keypoint, candidate)
  proposals.reserve(candidates.size());
  for (size_t c = 0; c < candidates.size(); ++c) {
    const Proposal& p = best[c];
    if (p.keypoint < 0) continue;
    if (p.distance < best_dist[static_cast<size_t>(p.keypoint)]) {
      best_dist[static_cast<size_t>(p.keypoint)] = p.distance;
      proposals.push_back({p.keypoint, static_cast<int>(c)});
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
