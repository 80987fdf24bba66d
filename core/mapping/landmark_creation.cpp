// New landmarks and duplicate fusion (see landmark_creation.hpp).
#include "core/mapping/landmark_creation.hpp"

#include <cmath>
#include <limits>
#include <numbers>

#include "core/features/matching.hpp"
#include "core/geometry/so3.hpp"
#include "core/geometry/triangulation.hpp"
#include "core/mapping/epipolar_buckets.hpp"

namespace qdslam {
std::vector<LandmarkId> triangulate_pair(Map& map, KeyframeId a_id, KeyframeId b_id, const PinholeCamera& camera,
                                         const MappingConfig& config) {
  std::vector<LandmarkId> created;
  const Keyframe* a = map.keyframe(a_id);
  const Keyframe* b = map.keyframe(b_id);
  if (!a || !b) return created;
  const FrameData& fa = *a->frame;
  const FrameData& fb = *b->frame;
  const SE3d T_a_w = a->T_c_w(), T_b_w = b->T_c_w();
  const SE3d T_b_a = T_b_w * a->T_w_c;
  const Eigen::Matrix3d E = skew(T_b_a.translation()) * T_b_a.linear();  // x_b^T E x_a = 0
  const double f = 0.5 * (camera.intrinsics().fx + camera.intrinsics().fy);
  const double cos_min_parallax = std::cos(config.min_parallax_deg * std::numbers::pi / 180.0);

  // The free keypoints of b, indexed by the angle at which epipolar lines through b's epipole (a's
  // centre seen from b) come near them, so that each line visits only the keypoints near it: the
  // same landmarks as the exhaustive scan, whose cost grew with the product of the two keyframes'
  // keypoint counts.
  std::vector<EpipolarBuckets::Point> free_b;
  for (size_t j = 0; j < fb.size(); ++j)
    if (b->landmarks[j] == kNoId && std::isfinite(fb.normalized[j].x()))
      free_b.push_back({f * fb.normalized[j].x(), f * fb.normalized[j].y(), 3.84 * fb.sigma2(j), static_cast<int>(j)});
  const Eigen::Vector3d& t = T_b_a.translation();
  const EpipolarBuckets buckets(std::move(free_b), Eigen::Vector3d(f * t.x(), f * t.y(), t.z()));
  std::vector<const EpipolarBuckets::Point*> candidates;

  std::vector<FeatureMatch> matches;
  std::vector<int> best_for_b(fb.size(), std::numeric_limits<int>::max());
  std::vector<int> owner_b(fb.size(), -1);
  for (size_t i = 0; i < fa.size(); ++i) {
    if (a->landmarks[i] != kNoId || !std::isfinite(fa.normalized[i].x())) continue;
    const Eigen::Vector3d line = E * fa.normalized[i].homogeneous();
    buckets.near_line({line.x(), line.y(), f * line.z()}, candidates);
    int best = std::numeric_limits<int>::max(), second = best, best_j = -1;
    for (const auto* c : candidates) {
      const int j = c->index;
      const int d = orb_distance(fa.descriptors, static_cast<int>(i), fb.descriptors, j);
      // Ties go to the lowest index, as a scan in index order would give them.
      if (d < best || (d == best && j < best_j)) {
        second = best;
        best = d;
        best_j = j;
      } else if (d < second) {
        second = d;
      }
    }
    // The whole epipolar line is searched, so a distinctive best match is what makes it trustworthy.
    if (best_j < 0 || best > config.max_descriptor_distance) continue;
    if (second != std::numeric_limits<int>::max() && best > config.triangulation_ratio * second) continue;
    if (best < best_for_b[static_cast<size_t>(best_j)]) {
      best_for_b[static_cast<size_t>(best_j)] = best;
      owner_b[static_cast<size_t>(best_j)] = static_cast<int>(i);
    }
  }
  for (size_t j = 0; j < fb.size(); ++j)
    if (owner_b[j] >= 0) matches.push_back({owner_b[j], static_cast<int>(j), best_for_b[j]});
  filter_by_orientation(matches, fa.keypoints, fb.keypoints);

  const auto& K = camera.intrinsics();
  const double scale_factor = fa.level_ratio();
  for (const auto& m : matches) {
    const auto ia = static_cast<size_t>(m.query), ib = static_cast<size_t>(m.train);
    const Eigen::Vector2d& xa = fa.normalized[ia];
    const Eigen::Vector2d& xb = fb.normalized[ib];
    // Rays must diverge enough for a usable depth.
    const Eigen::Vector3d ra = a->T_w_c.linear() * xa.homogeneous(), rb = b->T_w_c.linear() * xb.homogeneous();
    if (ra.dot(rb) / (ra.norm() * rb.norm()) > cos_min_parallax) continue;
    const auto p = triangulate_dlt(T_a_w, T_b_w, xa, xb);
    if (!p) continue;
    if ((T_a_w * *p).z() <= 0 || (T_b_w * *p).z() <= 0) continue;
    if (reprojection_error2(T_a_w, *p, xa, K.fx, K.fy) > 5.991 * fa.sigma2(ia)) continue;
    if (reprojection_error2(T_b_w, *p, xb, K.fx, K.fy) > 5.991 * fb.sigma2(ib)) continue;
    // Scale consistency: the distance ratio must agree with the pyramid level ratio.
    const double da = (*p - a->center()).norm(), db = (*p - b->center()).norm();
    if (da <= 0 || db <= 0) continue;
    const double ratio_dist = da / db;
    const double ratio_octave = fa.level_scales[static_cast<size_t>(fa.keypoints[ia].octave)] /
                                fb.level_scales[static_cast<size_t>(fb.keypoints[ib].octave)];
    if (ratio_dist * scale_factor * 1.5 < ratio_octave || ratio_dist > ratio_octave * scale_factor * 1.5) continue;
    const LandmarkId l = map.add_landmark(*p, a_id);
    map.add_observation(l, a_id, m.query);
    map.add_observation(l, b_id, m.train);
    map.update_landmark_appearance(l);
    created.push_back(l);
    a = map.keyframe(a_id);  // add_observation keeps node addresses (std::map), but stay explicit
    b = map.keyframe(b_id);
  }
  return created;
}

int fuse_into_keyframe(Map& map, KeyframeId kf_id, const std::vector<LandmarkId>& landmarks,
                       const PinholeCamera& camera) {
  const Map& reading = map;  // const reads do not mark views changed for the next snapshot
  const Keyframe* kf = reading.keyframe(kf_id);
  if (!kf) return 0;
  const FrameData& f = *kf->frame;
  const SE3d T_c_w = kf->T_c_w();
  const Eigen::Vector3d center = kf->center();
  const int levels = static_cast<int>(f.level_scales.size());
  const double log_scale = std::log(f.level_ratio());
  const auto& K = camera.intrinsics();
  int fused = 0;
  std::vector<int> near;
  for (LandmarkId l : landmarks) {
    const Landmark* lm = reading.landmark(l);
    if (!lm || lm->observations.count(kf_id) || lm->descriptor.empty()) continue;
    const Eigen::Vector3d p_c = T_c_w * lm->p_w;
    const auto px = camera.project(p_c);
    if (!px || !camera.in_image(*px)) continue;
    const Eigen::Vector3d ray = lm->p_w - center;
    const double dist = ray.norm();
    if (lm->max_distance > 0 && (dist < 0.8 * lm->min_distance || dist > 1.2 * lm->max_distance)) continue;
    if (ray.dot(lm->normal) < 0.5 * dist) continue;
    int level = lm->max_distance > 0 ? static_cast<int>(std::ceil(std::log(lm->max_distance / dist) / log_scale)) : 0;
    level = std::clamp(level, 0, levels - 1);
    const double radius = 3.0 * f.level_scales[static_cast<size_t>(level)];
    f.grid.query({static_cast<float>(px->x()), static_cast<float>(px->y())}, static_cast<float>(radius),
                 std::max(0, level - 1), std::min(levels - 1, level + 1), near);
    int best = 51, best_k = -1;
    for (int k : near) {
      const auto uk = static_cast<size_t>(k);
      if (!std::isfinite(f.normalized[uk].x())) continue;
      if (reprojection_error2(T_c_w, lm->p_w, f.normalized[uk], K.fx, K.fy) > 5.991 * f.sigma2(uk)) continue;
      const int d = orb_distance(lm->descriptor.ptr<std::uint8_t>(), f.descriptors.ptr<std::uint8_t>(k));
      if (d < best) {
        best = d;
        best_k = k;
      }
    }
    if (best_k < 0) continue;
    const LandmarkId existing = reading.keyframe(kf_id)->landmarks[static_cast<size_t>(best_k)];
    if (existing != kNoId && existing != l) {
      const Landmark* other = reading.landmark(existing);
      if (other && other->observations.size() > lm->observations.size()) {
        map.merge_landmarks(l, existing);
      } else {
        map.merge_landmarks(existing, l);
      }
    } else if (existing == kNoId) {
      map.add_observation(l, kf_id, best_k);
      map.update_landmark_appearance(l);
    }
    ++fused;
  }
  return fused;
}

int cull_redundant_keyframes(Map& map, KeyframeId kf, const MappingConfig& config) {
  if (config.redundant_keyframe_ratio >= 1.0 || !map.keyframe_count()) return 0;
  const Map& reading = map;  // reads through const access do not mark views for the snapshot
  const KeyframeId first = map.keyframes().begin()->first;
  int culled = 0;
  for (KeyframeId n : map.covisible(kf)) {
    if (n == first || n == kf) continue;
    const Keyframe* k = reading.keyframe(n);
    if (!k) continue;
    // Only a landmark seen by more than three keyframes can be redundant: a keyframe with too few
    // of those cannot be culled, which is decided without the walk over their observations below
    // (most of this function's time, for every covisible keyframe of every new one).
    int total = 0, redundant = 0, candidates = 0;
    for (LandmarkId l : k->landmarks) {
      const Landmark* lm = reading.landmark(l);
      if (!lm) continue;
      ++total;
      if (lm->observations.size() > 3) ++candidates;
    }
    if (total == 0 || !(candidates > config.redundant_keyframe_ratio * total)) continue;
    for (size_t i = 0; i < k->landmarks.size(); ++i) {
      const Landmark* lm = reading.landmark(k->landmarks[i]);
      if (!lm || lm->observations.size() <= 3) continue;
      const int level = k->frame->keypoints[i].octave;
      int others = 0;
      for (const auto& [oid, okp] : lm->observations) {
        if (oid == n) continue;
        const Keyframe* o = reading.keyframe(oid);
        if (o && o->frame->keypoints[static_cast<size_t>(okp)].octave <= level + 1 && ++others >= 3) break;
      }
      if (others >= 3) ++redundant;
    }
    if (redundant > config.redundant_keyframe_ratio * total) {
      map.erase_keyframe(n);
      ++culled;
    }
  }
  return culled;
}

}  // namespace qdslam
