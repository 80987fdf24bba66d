// The trajectory of every tracked frame, re-anchored at the end on the keyframes' final poses.
//
// A frame's pose is kept relative to its reference keyframe (TrackingOutput::reference / T_c_ref);
// the trajectory is composed when asked, from the newest pose of that keyframe: the final map's if
// the keyframe survived. A culled keyframe follows the keyframe nearest to it in id that was still
// in the map when it went, at the relative pose the two had then (ORB-SLAM keeps culled keyframes
// relative to their parent the same way): so a loop closed after a keyframe was culled moves the
// frames that referred to it too. A frame that became a keyframe takes that keyframe's pose. So the bundle
// adjustment that happened after a frame was tracked also corrects that frame, which is how
// ORB-SLAM and stella_vslam write their frame trajectories. The poses as they were published live
// are the other view (qdslam-run writes both). A merged map's keyframes follow their new ids in
// the map they were merged into (MapSnapshot::merges).
#pragma once

#include <cstdint>
#include <map>
#include <utility>
#include <vector>

#include "core/geometry/pose.hpp"
#include "core/map/map.hpp"
#include "core/tracking/tracker.hpp"

namespace qdslam {

class RefinedTrajectory {
 public:
  // A tracker output; frames without a pose are ignored. Its snapshot's keyframe poses are noted.
  void add(const TrackingOutput& out);
  // Notes the keyframe poses of a snapshot not seen before (a newer version of a map replaces older
  // poses; the same or an older version is skipped at the cost of one lookup).
  void observe(const MapSnapshot& snapshot);
  // Every added frame, in order; `final_map` (optional) is observed first, and then only the
  // frames tracked in it or in a map merged into it are kept: the others (a map tracking left and
  // the atlas never merged, a young map that was reset) have poses in another world.
  Trajectory compose(const MapSnapshotPtr& final_map = nullptr);
  // The frames tracked in `final_map` itself (all without one), as tracked, before any later
  // correction: a merged map's frames were published in its own world.
  Trajectory live(const MapSnapshotPtr& final_map = nullptr) const;
  // The frame indices of those frames, in order.
  std::vector<std::size_t> frame_indices(const MapSnapshotPtr& final_map = nullptr) const;
  // Frames added (with a pose) in all maps.
  std::size_t size() const { return frames_.size(); }

 private:
  struct Frame {
    double timestamp = 0;
    std::size_t frame_index = 0;
    SE3d T_w_c;  // as tracked
    std::uint64_t map_id = 0;
    KeyframeId reference = kNoId;
    SE3d T_c_ref;
  };
  using Key = std::pair<std::uint64_t, KeyframeId>;  // (map id, keyframe id): a reset starts a new map
  std::vector<Frame> frames_;
  // The pose of a keyframe: the newest known one while it is in the map, else its anchor's
  // composed with the relative pose (depth-bounded: anchors may have been culled in turn).
  SE3d keyframe_pose(const Key& key, int depth = 0) const;

  std::map<Key, SE3d> keyframe_pose_;                                           // newest known T_w_c per keyframe
  std::map<Key, std::pair<Key, SE3d>> anchor_;  // culled keyframe -> (keyframe it follows, T_anchor_kf)
  std::map<std::pair<std::uint64_t, std::size_t>, KeyframeId> frame_keyframe_;  // (map, frame index) -> keyframe
  std::map<std::uint64_t, std::uint64_t> version_;  // newest snapshot version observed per map
  // Merges: map -> the map it was merged into, and per map the merge records applied so far.
  std::map<std::uint64_t, std::uint64_t> merged_into_;
  std::map<std::uint64_t, double> merge_scale_;  // map -> units of the map it went into per unit of it
  std::map<std::uint64_t, std::size_t> merges_seen_;
  std::uint64_t resolve(std::uint64_t map_id) const;  // the map a map's keyframes are in now
  double scale_to_now(std::uint64_t map_id) const;    // units of that map per unit of this one
  void apply_merge(const MapMerge& merge, std::uint64_t into);
  bool kept(const Frame& f, const MapSnapshotPtr& final_map) const;
};

}  // namespace qdslam
