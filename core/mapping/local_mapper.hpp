// The local-mapping stage: owns the map (DESIGN.md rule 1). For each keyframe request it inserts the
// keyframe, culls doubtful recent landmarks, triangulates new ones with covisible keyframes, fuses
// duplicates, runs local bundle adjustment and culls redundant keyframes; then publishes a snapshot.
#pragma once

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/map/map_messages.hpp"
#include "core/mapping/bundle_adjustment.hpp"
#include "core/mapping/mapping_config.hpp"

namespace qdslam {

// CPU time of the mapping thread per step of one request (ms, CLOCK_THREAD_CPUTIME_ID).
struct MappingProfile {
  double insert_ms = 0;       // observations, appearance, covisibility, recent-landmark culling
  double triangulate_ms = 0;  // new landmarks
  double fuse_ms = 0;         // duplicate fusion
  double ba_ms = 0;           // local bundle adjustment
  double cull_ms = 0;         // redundant keyframes
  double snapshot_ms = 0;     // the published copy
  double masks_ms = 0;        // the keyframe's densification masks (made by the pipeline, before the insertion)
  double total_ms = 0;
};

struct MappingOutput {
  MapSnapshotPtr snapshot;         // the map after this request (null if there is no map)
  KeyframeId keyframe = kNoId;     // inserted keyframe, if any
  int new_landmarks = 0;
  int fused = 0;
  int culled_landmarks = 0;
  int culled_keyframes = 0;
  std::size_t snapshot_changes = 0;  // keyframe and landmark views the snapshot rebuilt
  BundleAdjustmentReport ba;
  std::string message;
  MappingProfile cpu;
};

class LocalMapper {
 public:
  LocalMapper(const MappingConfig& config, const PinholeCamera& camera);

  // `abort_ba` may be set by the scheduler when another request is waiting (cuts local BA short).
  MappingOutput process(MappingRequest request, const std::atomic<bool>* abort_ba = nullptr);

  const Map* map() const { return map_.get(); }
  // For map files: replace the map (loading) or read it (saving) between requests.
  void set_map(std::shared_ptr<Map> map);
  std::shared_ptr<const Map> shared_map() const { return map_; }
  // The map for the stages that run after local mapping on its thread (loop closing), between
  // requests; never from another thread. Null when there is no map.
  Map* mutable_map() { return map_.get(); }

  // The atlas: the inactive maps, oldest first (mapping thread only, between requests). A map
  // joins when tracking starts a new one or switches back to another; merging removes it.
  const std::vector<std::shared_ptr<Map>>& atlas() const { return atlas_; }
  // Removes a map from the atlas (it was merged into the active one); false if it is not there.
  bool remove_from_atlas(std::uint64_t map_id);
  // Maps made active by set_map() (initial maps, a loaded one); a switch back to an atlas map is not one.
  std::size_t maps_started() const { return maps_started_; }

 private:
  MappingOutput process_request(MappingRequest request, const std::atomic<bool>* abort_ba);
  MappingOutput insert_keyframe(KeyframeRequest& req, const std::atomic<bool>* abort_ba);
  int cull_recent_landmarks();
  int triangulate_new_landmarks(KeyframeId kf);
  int fuse_duplicates(KeyframeId kf);
  // The active map joins the atlas (unless it is young or the atlas keeps no maps); none is active then.
  void retire_active();

  MappingConfig config_;
  PinholeCamera camera_;
  std::shared_ptr<Map> map_;
  std::vector<std::shared_ptr<Map>> atlas_;
  std::size_t maps_started_ = 0;
  std::vector<LandmarkId> recent_;
};

}  // namespace qdslam
