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
  for (const auto& [id, kf] : snapshot.keyframes) {
    keyframe_pose_[{snapshot.map_id, id}] = kf.T_w_c;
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
      t.push_back({f.timestamp, keyframe_pose_.at({f.map_id, own->second})});
      continue;
    }
    const auto ref = keyframe_pose_.find({f.map_id, f.reference});
    t.push_back(
        {f.timestamp, ref == keyframe_pose_.end() ? f.T_w_c : orthonormalized(ref->second * f.T_c_ref.inverse())});
  }
  return t;
}

}  // namespace qdslam
