// Place verification (see place_match.hpp).
#include "core/loop/place_match.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include "core/features/matching.hpp"
#include "core/loop/sim3_solver.hpp"

namespace qdslam {
namespace {

// Features are compared only under the same vocabulary node this many levels above the words:
// on a 5-level tree level 3 holds 512 nodes, a handful of features of a frame each.
constexpr int kDirectLevelsAboveWords = 2;
constexpr int kMaxDescriptorDistance = 50;  // Hamming, as local mapping's fusion
constexpr double kMatchRatio = 0.75;        // best / second best among the features of a node
constexpr double kGuidedChi2 = 9.21;

}  // namespace

PlaceWords place_words(const Vocabulary& vocabulary, const FrameData& frame) {
  PlaceWords w;
  const int level = std::max(1, vocabulary.levels() - kDirectLevelsAboveWords);
  w.bow = vocabulary.transform(frame.descriptors, level, w.direct);
  return w;
}

std::vector<LandmarkId> landmarks_of(const Map& map, const std::vector<KeyframeId>& keyframes) {
  std::vector<LandmarkId> out;
  std::set<LandmarkId> seen;
  for (KeyframeId id : keyframes)
    if (const Keyframe* k = map.keyframe(id))
      for (LandmarkId l : k->landmarks)
        if (l != kNoId && map.landmark(l) && seen.insert(l).second) out.push_back(l);
  return out;
}

bool match_place(const Map& map, KeyframeId kf, const PlaceWords& wk, const Map& cmap, KeyframeId cand,
                 const PlaceWords& wc, const LoopConfig& config, const PinholeCamera& camera, PlaceMatch& out) {
  const Keyframe* K = map.keyframe(kf);
  const Keyframe* C = cmap.keyframe(cand);
  if (!K || !C) return false;
  const FrameData& fk = *K->frame;
  const FrameData& fc = *C->frame;

  // Descriptor matches between landmark-bearing keypoints under the same vocabulary node.
  std::vector<FeatureMatch> matches;
  std::vector<int> best_for_train(fc.size(), -1);
  for (auto ik = wk.direct.begin(), ic = wc.direct.begin(); ik != wk.direct.end() && ic != wc.direct.end();) {
    if (ik->first < ic->first) {
      ++ik;
      continue;
    }
    if (ic->first < ik->first) {
      ++ic;
      continue;
    }
    for (int i : ik->second) {
      const LandmarkId li = K->landmarks[static_cast<std::size_t>(i)];
      if (li == kNoId || !map.landmark(li)) continue;
      BestTwo b;
      for (int j : ic->second) {
        const LandmarkId lj = C->landmarks[static_cast<std::size_t>(j)];
        if (lj == kNoId || !cmap.landmark(lj)) continue;
        b.add(orb_distance(fk.descriptors, i, fc.descriptors, j), j);
      }
      const int best = b.best, best_j = b.index;
      if (!b.found() || best > kMaxDescriptorDistance || best >= kMatchRatio * b.second) continue;
      int& slot = best_for_train[static_cast<std::size_t>(best_j)];
      if (slot >= 0 && matches[static_cast<std::size_t>(slot)].distance <= best) continue;
      if (slot >= 0) {
        matches[static_cast<std::size_t>(slot)] = {i, best_j, best};
      } else {
        slot = static_cast<int>(matches.size());
        matches.push_back({i, best_j, best});
      }
    }
    ++ik;
    ++ic;
  }
  filter_by_orientation(matches, fk.keypoints, fc.keypoints);

  const SE3d T_kw = K->T_c_w(), T_cw = C->T_c_w();
  std::vector<Sim3Pair> pairs;
  std::vector<FeatureMatch> used;
  for (const FeatureMatch& m : matches) {
    const LandmarkId li = K->landmarks[static_cast<std::size_t>(m.query)];
    const LandmarkId lj = C->landmarks[static_cast<std::size_t>(m.train)];
    if (&map == &cmap && li == lj) continue;  // already one landmark: no evidence about the drift
    Sim3Pair p;
    p.p1 = T_kw * map.landmark(li)->p_w;
    p.p2 = T_cw * cmap.landmark(lj)->p_w;
    p.xn1 = fk.normalized[static_cast<std::size_t>(m.query)];
    p.xn2 = fc.normalized[static_cast<std::size_t>(m.train)];
    if (!p.xn1.allFinite() || !p.xn2.allFinite()) continue;
    p.sigma2_1 = fk.sigma2(static_cast<std::size_t>(m.query));
    p.sigma2_2 = fc.sigma2(static_cast<std::size_t>(m.train));
    pairs.push_back(p);
    used.push_back(m);
  }
  out.bow_matches = static_cast<int>(pairs.size());
  if (out.bow_matches < config.min_bow_matches) return false;

  Sim3Options so;
  so.iterations = config.ransac_iterations;
  so.min_inliers = config.min_sim3_inliers;
  so.fx = camera.intrinsics().fx;
  so.fy = camera.intrinsics().fy;
  so.seed = config.ransac_seed + kf;
  const Sim3Result sim3 = estimate_sim3(pairs, so);
  out.inliers = static_cast<int>(sim3.inliers.size());
  if (!sim3.ok) return false;
  out.S12 = sim3.S12;

  // Guided search: the candidate's neighbourhood's landmarks, carried into the new keyframe by
  // the Sim3, matched by projection. Many matches there mean a whole place agrees, not a few points.
  out.matches.assign(fk.size(), kNoId);
  std::vector<int> best_dist(fk.size(), std::numeric_limits<int>::max());
  for (int i : sim3.inliers) {
    const FeatureMatch& m = used[static_cast<std::size_t>(i)];
    out.matches[static_cast<std::size_t>(m.query)] = C->landmarks[static_cast<std::size_t>(m.train)];
    best_dist[static_cast<std::size_t>(m.query)] = -1;  // a verified inlier is never replaced
  }
  std::vector<KeyframeId> loop_side = cmap.covisible(cand, kPlaceNeighbours);
  loop_side.push_back(cand);
  const auto& Kin = camera.intrinsics();
  const int levels = static_cast<int>(fk.level_scales.size());
  const double log_scale = std::log(fk.level_ratio());
  std::vector<int> near;
  for (LandmarkId l : landmarks_of(cmap, loop_side)) {
    const Landmark* lm = cmap.landmark(l);
    if (lm->descriptor.empty()) continue;
    const Eigen::Vector3d p1 = out.S12 * (T_cw * lm->p_w);
    if (!(p1.z() > 0)) continue;
    const auto px = camera.project(p1);
    if (!px || !camera.in_image(*px)) continue;
    // The landmark's distance range is in the old place's scale; so is p1 / s.
    const double dist = p1.norm() / out.S12.s;
    if (lm->max_distance > 0 && (dist < 0.8 * lm->min_distance || dist > 1.2 * lm->max_distance)) continue;
    int level = lm->max_distance > 0 ? static_cast<int>(std::ceil(std::log(lm->max_distance / dist) / log_scale)) : 0;
    level = std::clamp(level, 0, levels - 1);
    const double radius = 3.0 * fk.level_scales[static_cast<std::size_t>(level)];
    fk.grid.query({static_cast<float>(px->x()), static_cast<float>(px->y())}, static_cast<float>(radius),
                  std::max(0, level - 1), std::min(levels - 1, level + 1), near);
    int best = kMaxDescriptorDistance + 1, best_k = -1;
    for (int k : near) {
      const auto uk = static_cast<std::size_t>(k);
      const Eigen::Vector2d& xn = fk.normalized[uk];
      if (!xn.allFinite()) continue;
      const double ex = (p1.x() / p1.z() - xn.x()) * Kin.fx, ey = (p1.y() / p1.z() - xn.y()) * Kin.fy;
      if (ex * ex + ey * ey > kGuidedChi2 * fk.sigma2(uk)) continue;
      const int d = orb_distance(lm->descriptor.ptr<std::uint8_t>(), fk.descriptors.ptr<std::uint8_t>(k));
      if (d < best) {
        best = d;
        best_k = k;
      }
    }
    if (best_k < 0) continue;
    const auto uk = static_cast<std::size_t>(best_k);
    if (best < best_dist[uk]) {
      best_dist[uk] = best;
      out.matches[uk] = l;
    }
  }
  out.loop_matches =
      static_cast<int>(std::count_if(out.matches.begin(), out.matches.end(), [](LandmarkId l) { return l != kNoId; }));
  return out.loop_matches >= config.min_loop_matches;
}

int fuse_place_matches(Map& map, KeyframeId kf, const std::vector<LandmarkId>& matches,
                       const std::function<void(LandmarkId)>& before_merge) {
  int fused = 0;
  for (std::size_t i = 0; i < matches.size(); ++i) {
    const LandmarkId theirs = matches[i];
    if (theirs == kNoId || !map.landmark(theirs)) continue;
    const LandmarkId mine = map.keyframe(kf)->landmarks[i];
    if (mine == theirs) continue;
    if (mine != kNoId && map.landmark(mine)) {
      if (before_merge) before_merge(mine);
      map.merge_landmarks(mine, theirs);
    } else {
      map.add_observation(theirs, kf, static_cast<int>(i));
      map.update_landmark_appearance(theirs);
    }
    ++fused;
  }
  return fused;
}

BundleAdjustmentReport bounded_global_ba(Map& map, const PinholeCamera& camera, int iterations,
                                         const std::atomic<bool>* stop) {
  BundleAdjustmentReport report;
  if (iterations > 0) {
    BundleAdjustmentOptions o;
    o.iterations = iterations;
    report = global_bundle_adjustment(map, camera, o, stop);
  }
  if (!report.ok)
    for (const auto& [id, lm] : map.landmarks()) map.update_landmark_appearance(id);
  return report;
}

}  // namespace qdslam
