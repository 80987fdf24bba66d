// The map store: the single owner of keyframes, landmarks and their graphs (DESIGN.md rule 1).
// Only the local-mapping stage mutates it; every other reader gets an immutable MapSnapshot.
// Edges are ids, never pointers: keyframe -> landmark per keypoint, landmark -> (keyframe, keypoint)
// observations, the covisibility graph (shared landmarks) and the spanning tree (strongest parent).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <map>
#include <memory>
#include <optional>
#include <unordered_map>
#include <vector>

#include "core/base/error.hpp"
#include "core/geometry/pose.hpp"
#include "core/map/flat_map.hpp"
#include "core/map/frame_data.hpp"
#include "core/map/shared_table.hpp"

namespace qdslam {

struct Keyframe {
  KeyframeId id = kNoId;
  FrameDataPtr frame;
  SE3d T_w_c = SE3d::Identity();
  std::vector<LandmarkId> landmarks;  // per keypoint, kNoId where unmatched
  KeyframeId parent = kNoId;          // spanning tree

  Eigen::Vector3d center() const { return T_w_c.translation(); }
  SE3d T_c_w() const { return T_w_c.inverse(); }
};

struct Landmark {
  LandmarkId id = kNoId;
  Eigen::Vector3d p_w = Eigen::Vector3d::Zero();
  cv::Mat descriptor;                        // 1 x 32, the observation with the least median distance
  FlatMap<KeyframeId, int> observations;     // keyframe -> keypoint index
  KeyframeId reference = kNoId;              // keyframe that created it
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // mean viewing direction
  double min_distance = 0.0, max_distance = 0.0;      // scale-invariance range of the descriptor
  int visible = 1;                           // times it was predicted in view by tracking
  int found = 1;                             // times tracking matched it
  std::size_t created_at_keyframe = 0;       // map keyframe count when created (for culling recent ones)

  double found_ratio() const { return static_cast<double>(found) / std::max(1, visible); }
};

// A map merged into another: its id and where each of its keyframes went (so that what referred
// to them, such as a frame's reference keyframe, can follow).
struct MapMerge {
  std::uint64_t from_map = 0;
  std::vector<std::pair<KeyframeId, KeyframeId>> keyframes;  // (id in the merged map, id in this one)
  double scale = 1.0;  // this map's units per unit of the merged map (monocular maps differ in scale)
};

// Immutable copy of what tracking and the publishers need. Its tables share every view that did
// not change with the previous snapshot of the same map (SharedTable), so taking one after each
// update costs what the update changed, not the size of the map.
struct MapSnapshot {
  struct KeyframeView {
    KeyframeId id = kNoId;
    SE3d T_w_c;
    FrameDataPtr frame;
    std::vector<LandmarkId> landmarks;
    // The kViewCovisible strongest neighbours, by decreasing weight (ties: lower id first). Bounded so
    // that a new keyframe's weights with its many neighbours in a revisited place change the views
    // of only the neighbours whose strongest list it enters or leaves. Tracking's local map reads at
    // most 2 x tracking.local_keyframes + 3 entries of a list (43 by default), so up to
    // local_keyframes 30 it sees what the whole list would give; with 20 entries it did not, and the
    // long sweeps tracked differently.
    std::vector<std::pair<KeyframeId, int>> covisible;
    static constexpr std::size_t kViewCovisible = 64;
  };
  struct LandmarkView {
    LandmarkId id = kNoId;
    Eigen::Vector3d p_w;
    cv::Mat descriptor;
    Eigen::Vector3d normal;
    double min_distance = 0, max_distance = 0;
    int observations = 0;
    std::vector<KeyframeId> observers;  // keyframes that see it (tracking's local map)
  };
  std::uint64_t map_id = 0;   // which Map object this is a copy of (a reset makes a new map)
  std::uint64_t version = 0;  // increases with every change of that map
  SharedTable<KeyframeView> keyframes;    // iterated in id order
  SharedTable<LandmarkView> landmarks;
  std::vector<KeyframeId> keyframe_order;  // by id (creation order)
  // The maps merged into this one so far, in order (null: none).
  std::shared_ptr<const std::vector<MapMerge>> merges;

  const KeyframeView* keyframe(KeyframeId id) const { return keyframes.get(id); }
  const LandmarkView* landmark(LandmarkId id) const { return landmarks.get(id); }
};
using MapSnapshotPtr = std::shared_ptr<const MapSnapshot>;

// Median z, in the keyframe's camera, of the snapshot's landmarks it observes (positive, finite
// depths only); nullopt when it observes none or its pose is not finite.
std::optional<double> keyframe_median_depth(const MapSnapshot& snapshot, const MapSnapshot::KeyframeView& keyframe);

// Large class: the one owner of keyframes and landmarks. Every edit keeps the links both ways
// (keyframe keypoint <-> landmark observation), the covisibility weights and the change marks
// that make snapshot() incremental consistent with each other, which needs the edits and the
// bookkeeping in one class; storage (SharedTable) and the snapshot views are separate.
class Map {
 public:
  Map();
  std::uint64_t id() const { return id_; }
  KeyframeId add_keyframe(FrameDataPtr frame, const SE3d& T_w_c);
  LandmarkId add_landmark(const Eigen::Vector3d& p_w, KeyframeId reference);

  // Links keypoint `kp` of keyframe `kf` with landmark `lm` (replaces an earlier link of that keypoint).
  void add_observation(LandmarkId lm, KeyframeId kf, int kp);
  void erase_observation(LandmarkId lm, KeyframeId kf);
  // Removes the landmark and every link to it.
  void erase_landmark(LandmarkId lm);
  // Removes the keyframe and its observations; children in the spanning tree are re-parented.
  void erase_keyframe(KeyframeId kf);
  // Merges `from` into `into` (duplicate fusion): observations move, `from` is erased.
  void merge_landmarks(LandmarkId from, LandmarkId into);

  // Recomputes the descriptor, normal and distance range of a landmark from its observations.
  void update_landmark_appearance(LandmarkId lm);
  // Only the normal and distance range: what moving the landmark or its observers changes (the
  // descriptor depends on the observations alone).
  void update_landmark_geometry(LandmarkId lm);
  // Recounts the covisibility weights of kf with every keyframe sharing landmarks; sets its parent.
  void update_covisibility(KeyframeId kf);
  // Neighbours of kf by decreasing shared-landmark count; at most n (0 = all) with weight >= min_weight.
  std::vector<KeyframeId> covisible(KeyframeId kf, std::size_t n = 0, int min_weight = 1) const;
  int covisibility_weight(KeyframeId a, KeyframeId b) const;

  // Mutable access marks the keyframe / landmark as changed for the next snapshot (so reading
  // through a non-const Map costs snapshot work: prefer the const overloads for reading).
  Keyframe* keyframe(KeyframeId id);
  const Keyframe* keyframe(KeyframeId id) const;
  Landmark* landmark(LandmarkId id);
  const Landmark* landmark(LandmarkId id) const;
  const std::map<KeyframeId, Keyframe>& keyframes() const { return keyframes_; }
  const std::unordered_map<LandmarkId, Landmark>& landmarks() const { return landmarks_; }
  std::size_t keyframe_count() const { return keyframes_.size(); }
  std::size_t landmark_count() const { return landmarks_.size(); }
  // Median depth of the landmarks seen by kf (in kf's camera); nullopt when it sees none.
  std::optional<double> median_depth(KeyframeId kf) const;

  // The map as it is now. Rebuilds the views of what changed since the previous call and shares the
  // rest with it; call it from the thread that mutates the map (it updates that cache), and do not
  // keep a Keyframe* / Landmark* across it to write through later (that write would be missed).
  MapSnapshotPtr snapshot() const;
  // Keyframe and landmark views rebuilt by the last snapshot() (what it cost beyond a pointer copy).
  std::size_t last_snapshot_changes() const { return last_snapshot_changes_; }
  void clear();
  // Notes that another map was merged into this one (after its keyframes were added here).
  void record_merge(MapMerge merge);
  const std::vector<MapMerge>& merges() const;

  // Ids continue across erase; exposed for map files.
  KeyframeId next_keyframe_id() const { return next_kf_; }
  LandmarkId next_landmark_id() const { return next_lm_; }
  // Restores a keyframe / landmark with a given id (map loading). Throws InputError on a duplicate id.
  Keyframe& restore_keyframe(KeyframeId id, FrameDataPtr frame, const SE3d& T_w_c);
  Landmark& restore_landmark(LandmarkId id, const Eigen::Vector3d& p_w);
  // Raises the id counters (map loading); never lowers them below ids in use.
  void restore_next_ids(KeyframeId next_keyframe, LandmarkId next_landmark) {
    next_kf_ = std::max(next_kf_, next_keyframe);
    next_lm_ = std::max(next_lm_, next_landmark);
  }

 private:
  std::uint64_t id_;
  std::map<KeyframeId, Keyframe> keyframes_;  // ordered: creation order = id order
  std::unordered_map<LandmarkId, Landmark> landmarks_;
  std::unordered_map<KeyframeId, std::unordered_map<KeyframeId, int>> covis_;
  KeyframeId next_kf_ = 0;
  LandmarkId next_lm_ = 0;
  std::uint64_t version_ = 0;
  std::shared_ptr<const std::vector<MapMerge>> merges_;

  // Ids whose views changed since the last snapshot (a flag per id plus the list of flagged ids).
  struct ChangeSet {
    std::vector<std::uint8_t> flag;
    std::vector<std::uint32_t> ids;
    void mark(std::uint32_t id) {
      if (id >= flag.size()) flag.resize(std::max<std::size_t>(id + 1, flag.size() * 2), 0);
      if (!flag[id]) {
        flag[id] = 1;
        ids.push_back(id);
      }
    }
    void reset() {
      for (std::uint32_t id : ids) flag[id] = 0;
      ids.clear();
    }
  };
  void changed_keyframe(KeyframeId id) { changed_kf_.mark(id); }
  // Marks `other` changed if its weight with `kf` becoming `weight` (0 = edge removed) can change
  // its view's strongest-neighbour list.
  void changed_covisibility(KeyframeId other, KeyframeId kf, int weight);
  void changed_landmark(LandmarkId id) { changed_lm_.mark(id); }
  Keyframe* find_keyframe(KeyframeId id);  // no change mark (for the map's own bookkeeping)
  Landmark* find_landmark(LandmarkId id);
  MapSnapshot::KeyframeView keyframe_view(const Keyframe& kf) const;
  MapSnapshot::LandmarkView landmark_view(const Landmark& lm) const;

  // The views of the last snapshot, shared with it; updated by snapshot() from the change sets.
  mutable ChangeSet changed_kf_, changed_lm_;
  mutable SharedTable<MapSnapshot::KeyframeView> keyframe_views_;
  mutable SharedTable<MapSnapshot::LandmarkView> landmark_views_;
  mutable std::size_t last_snapshot_changes_ = 0;
};

}  // namespace qdslam
