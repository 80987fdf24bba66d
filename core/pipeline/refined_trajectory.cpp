// See refined_trajectory.hpp.
#include "core/pipeline/refined_trajectory.hpp"

#include "core/tracking/pose_optimizer.hpp"

namespace qdslam {

void RefinedTrajectory::observe(const MapSnapshot& snapshot) {
  auto [it, fresh] = version_.try_emplace(snapshot.map_id, snapshot.version);
  if (!fresh) {
    if (snapshot.version <= it->second) return;  // seen already, or older: keep the newer poses
    it->second = snapshot.version;
  }
  // Keyframes known alive that this snapshot no longer holds were culled: anchor each on the
  // nearest keyframe by id that it still holds, with the poses both had before this snapshot.
  const std::uint64_t m = snapshot.map_id;
  for (auto k = keyframe_pose_.lower_bound({m, 0}); k != keyframe_pose_.end() && k->first.first == m; ++k) {
    const KeyframeId id = k->first.second;
    if (snapshot.keyframe(id) || anchor_.count(k->first)) continue;
    const Key* best = nullptr;
    KeyframeId best_gap = kNoId;
    for (auto n = keyframe_pose_.lower_bound({m, 0}); n != keyframe_pose_.end() && n->first.first == m; ++n) {
      if (!snapshot.keyframe(n->first.second)) continue;
      const KeyframeId gap = n->first.second > id ? n->first.second - id : id - n->first.second;
      if (gap < best_gap) {
        best_gap = gap;
        best = &n->first;
      }
    }
    if (best) anchor_[k->first] = {*best, keyframe_pose_.at(*best).inverse() * k->second};
  }
  for (const auto& [id, kf] : snapshot.keyframes) {
    keyframe_pose_[{snapshot.map_id, id}] = kf.T_w_c;
    anchor_.erase({snapshot.map_id, id});
    if (kf.frame) frame_keyframe_[{snapshot.map_id, kf.frame->frame_index}] = id;
  }
}

void RefinedTrajectory::add(const TrackingOutput& out) {
  if (out.map) observe(*out.map);
  if (!out.T_w_c) return;
  Frame f;
  f.timestamp = out.timestamp;
  f.frame_index = out.frame_index;
  f.T_w_c = *out.T_w_c;
  if (out.map && out.reference != kNoId) {
    f.map_id = out.map->map_id;
    f.reference = out.reference;
    f.T_c_ref = out.T_c_ref;
  }
  frames_.push_back(f);
}

Trajectory RefinedTrajectory::live() const {
  Trajectory t;
  t.reserve(frames_.size());
  for (const auto& f : frames_) t.push_back({f.timestamp, f.T_w_c});
  return t;
}

Trajectory RefinedTrajectory::compose(const MapSnapshotPtr& final_map) {
  if (final_map) observe(*final_map);
  Trajectory t;
  t.reserve(frames_.size());
  for (const auto& f : frames_) {
    if (f.reference == kNoId) {  // no reference known: the pose as tracked
      t.push_back({f.timestamp, f.T_w_c});
      continue;
    }
    // A frame that became a keyframe is that keyframe; any other is T_w_ref * T_ref_c.
    const auto own = frame_keyframe_.find({f.map_id, f.frame_index});
    if (own != frame_keyframe_.end()) {
      t.push_back({f.timestamp, keyframe_pose({f.map_id, own->second})});
      continue;
    }
    const Key ref{f.map_id, f.reference};
    t.push_back({f.timestamp, keyframe_pose_.count(ref) ? orthonormalized(keyframe_pose(ref) * f.T_c_ref.inverse())
                                                        : f.T_w_c});
  }
  return t;
}

SE3d RefinedTrajectory::keyframe_pose(const Key& key, int depth) const {
  constexpr int kMaxAnchorChain = 10000;
  const auto a = anchor_.find(key);
  if (a == anchor_.end() || depth > kMaxAnchorChain) return keyframe_pose_.at(key);
  return orthonormalized(keyframe_pose(a->second.first, depth + 1) * a->second.second);
}

}  // namespace qdslam
