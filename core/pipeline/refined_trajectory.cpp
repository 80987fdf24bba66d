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
  // Keyframes of a map merged into this one follow their new ids (at the identity: the merge
  // moved them with the map they joined).
  if (snapshot.merges) {
    std::size_t& seen = merges_seen_[m];
    for (; seen < snapshot.merges->size(); ++seen) apply_merge((*snapshot.merges)[seen], m);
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

void RefinedTrajectory::apply_merge(const MapMerge& merge, std::uint64_t into) {
  const std::uint64_t from = merge.from_map;
  merged_into_[from] = into;
  merge_scale_[from] = merge.scale;
  // Keyframes of the merged map culled after this trajectory last saw it (it was inactive, or
  // tracking had left it) are not in the record: they follow the recorded keyframe nearest by id,
  // as culled keyframes do.
  std::map<KeyframeId, KeyframeId> moved(merge.keyframes.begin(), merge.keyframes.end());
  for (auto k = keyframe_pose_.lower_bound({from, 0}); k != keyframe_pose_.end() && k->first.first == from; ++k) {
    const KeyframeId id = k->first.second;
    if (moved.count(id) || anchor_.count(k->first)) continue;
    const Key* best = nullptr;
    KeyframeId best_gap = kNoId;
    for (const auto& [old_id, new_id] : moved) {
      const auto known = keyframe_pose_.find({from, old_id});
      if (known == keyframe_pose_.end()) continue;
      const KeyframeId gap = old_id > id ? old_id - id : id - old_id;
      if (gap < best_gap) {
        best_gap = gap;
        best = &known->first;
      }
    }
    if (best) anchor_[k->first] = {*best, keyframe_pose_.at(*best).inverse() * k->second};
  }
  // The recorded ones are their new keyframes (their new pose is the merged one).
  for (const auto& [old_id, new_id] : moved) anchor_[{from, old_id}] = {{into, new_id}, SE3d::Identity()};
}

double RefinedTrajectory::scale_to_now(std::uint64_t map_id) const {
  double s = 1.0;
  for (std::size_t hops = 0; hops <= merged_into_.size(); ++hops) {
    const auto it = merged_into_.find(map_id);
    if (it == merged_into_.end()) break;
    s *= merge_scale_.at(map_id);
    map_id = it->second;
  }
  return s;
}

std::uint64_t RefinedTrajectory::resolve(std::uint64_t map_id) const {
  for (std::size_t hops = 0; hops <= merged_into_.size(); ++hops) {
    const auto it = merged_into_.find(map_id);
    if (it == merged_into_.end()) break;
    map_id = it->second;
  }
  return map_id;
}

bool RefinedTrajectory::kept(const Frame& f, const MapSnapshotPtr& final_map) const {
  return !final_map || f.reference == kNoId || resolve(f.map_id) == final_map->map_id;
}

Trajectory RefinedTrajectory::live(const MapSnapshotPtr& final_map) const {
  Trajectory t;
  t.reserve(frames_.size());
  for (const auto& f : frames_)
    if (!final_map || f.reference == kNoId || f.map_id == final_map->map_id) t.push_back({f.timestamp, f.T_w_c});
  return t;
}

std::vector<std::size_t> RefinedTrajectory::frame_indices(const MapSnapshotPtr& final_map) const {
  std::vector<std::size_t> out;
  for (const auto& f : frames_)
    if (kept(f, final_map)) out.push_back(f.frame_index);
  return out;
}

Trajectory RefinedTrajectory::compose(const MapSnapshotPtr& final_map) {
  if (final_map) observe(*final_map);
  Trajectory t;
  t.reserve(frames_.size());
  for (const auto& f : frames_) {
    if (!kept(f, final_map)) continue;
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
    if (!keyframe_pose_.count(ref)) {
      t.push_back({f.timestamp, f.T_w_c});
      continue;
    }
    SE3d T_ref_c = f.T_c_ref.inverse();
    T_ref_c.translation() *= scale_to_now(f.map_id);  // tracked in a map merged since: its units
    t.push_back({f.timestamp, orthonormalized(keyframe_pose(ref) * T_ref_c)});
  }
  return t;
}

SE3d RefinedTrajectory::keyframe_pose(const Key& key, int depth) const {
  constexpr int kMaxAnchorChain = 10000;
  const auto a = anchor_.find(key);
  if (a == anchor_.end() || depth > kMaxAnchorChain) return keyframe_pose_.at(key);
  // The chain ends in the map key's map went into (by merges), whose units the result is in; the
  // relative pose is in those of key's map.
  SE3d rel = a->second.second;
  rel.translation() *= scale_to_now(key.first);
  return orthonormalized(keyframe_pose(a->second.first, depth + 1) * rel);
}

}  // namespace qdslam
