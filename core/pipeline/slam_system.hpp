// The SLAM stages wired together in one place, used alike by qdslam-run, the benchmark and the
// server: tracking at frame rate, local mapping at keyframe rate.
//   Sequential mode: one thread; each mapping request is processed before the next frame —
//   deterministic, used by tests.
//   Threaded mode: local mapping is a Stage (core/base/stage.hpp) on its own thread behind a
//   blocking lane of mapping.queue_capacity; tracking never waits for it (a keyframe is not
//   requested while the lane is full; initial-map and reset messages are urgent and always get
//   through) and reads the newest published snapshot.
// Loop closing and map merging (core/loop) run after local mapping on the same thread, on the same
// map: the map keeps one owner, and the snapshot published after a closed loop or a merge is the
// corrected map. Local mapping keeps the maps tracking left (the atlas) for the merger.
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "core/base/stage.hpp"
#include "core/loop/global_ba_stage.hpp"
#include "core/loop/loop_closer.hpp"
#include "core/loop/map_merger.hpp"
#include "core/mapping/local_mapper.hpp"
#include "core/pipeline/system_config.hpp"
#include "core/tracking/tracker.hpp"

namespace qdslam {

struct StageTimings {
  std::vector<double> tracking_ms;  // per frame
  std::vector<double> mapping_ms;   // per keyframe request (local mapping and loop closing)
  std::vector<double> loop_ms;      // per keyframe request: loop closing's and map merging's share (thread CPU)
  // Per keyframe request, how the cost grows with the map: its size after the request, the
  // thread CPU of local mapping per step, and the views its snapshot rebuilt.
  std::vector<std::size_t> map_keyframes, map_landmarks, snapshot_changes;
  std::vector<MappingProfile> mapping_cpu;
  // CPU time (ms) of every track() call together, and of local mapping: its stage thread's in
  // threaded mode (loop closing and the snapshot's hand-over included), the requests' own
  // (mapping_cpu and loop_ms) in sequential mode.
  double tracking_cpu_ms = 0, mapping_thread_cpu_ms = 0;
};

class SlamSystem {
 public:
  SlamSystem(const SystemConfig& config, const PinholeCamera& camera, RunMode mode);
  ~SlamSystem();
  SlamSystem(const SlamSystem&) = delete;
  SlamSystem& operator=(const SlamSystem&) = delete;

  // Frames come from a recording read as fast as the stages go (threaded mode only): after a frame
  // that sent mapping a request, the next waits until mapping has processed it (and local BA is not
  // cut short), so a free-running replay gives the
  // sequential mode's trajectory. A live source must leave this off: there tracking never waits
  // and the camera's oldest frames are dropped.
  // A replay also keeps the global BA after a loop or a merge on the mapping thread (as sequential
  // runs do) rather than in the background.
  void set_replay(bool replay);

  // Tracks one frame. Never blocks on mapping in threaded mode (unless set_replay(true)).
  TrackingOutput track(const cv::Mat& image, std::size_t index, double timestamp, const cv::Mat& mask = {});
  // Waits until local mapping has processed every request sent so far, and a background global
  // BA has ended and been applied.
  void flush();
  // The newest map snapshot (after flush(): the final map).
  MapSnapshotPtr map() const;
  // Called on the mapping thread after each processed request (e.g. to publish keyframes).
  void on_mapping_output(std::function<void(const MappingOutput&)> callback);

  StageTimings timings() const;
  std::size_t keyframes_requested() const { return keyframes_requested_; }
  // Local mapping as a stage: its requests handled, latency, and the lane's depth.
  const Stage<MappingRequest>& mapping_stage() const { return mapping_; }
  // The loops closed so far, in order (after flush(): all of them).
  std::vector<LoopReport> loops() const;
  bool loop_closing() const { return static_cast<bool>(loop_); }
  // The maps merged so far, in order (after flush(): all of them).
  std::vector<MergeReport> merges() const;
  // The background global BAs after loops and merges (threaded runs; all zero otherwise).
  GlobalBaStats global_ba_stats() const;
  // The background global BA's stage (null without one: sequential runs, loop closing off).
  const GlobalBaStage* global_ba() const { return global_ba_.get(); }
  // Their numbers, without copying the reports (the server's status reads them every period).
  std::size_t loops_closed() const;
  std::size_t maps_merged() const;
  // Maps started (initialised, loaded or kept), and those in the atlas now besides the active one.
  std::size_t maps_started() const;
  std::size_t atlas_maps() const;
  // The map itself, for saving: only valid after flush() and while no frame is being tracked.
  std::shared_ptr<const Map> owned_map() const { return mapper_.shared_map(); }
  // What an offline run reports at its end (valid as owned_map()): the map with the most keyframes,
  // the active one or one the atlas never merged (null without a map), and its snapshot.
  std::shared_ptr<const Map> final_map() const;
  MapSnapshotPtr final_snapshot() const;
  // Replaces the map (loaded from a file) before tracking starts; tracking relocalises in it.
  void load_map(std::shared_ptr<Map> map);

 private:
  void run_mapping(MappingRequest& req);
  // Mapping thread: a finished background global BA into the active map.
  void apply_global_ba();
  void publish(const MapSnapshotPtr& s);

  SystemConfig config_;
  RunMode mode_;
  bool replay_ = false;
  Tracker tracker_;
  LocalMapper mapper_;
  std::unique_ptr<LoopCloser> loop_;  // null when loop closing is off
  std::unique_ptr<MapMerger> merger_;  // null when merging is off
  // Threaded runs with loop.background_global_ba: the global BA after a loop or a merge.
  std::unique_ptr<GlobalBaStage> global_ba_;
  std::atomic<bool> abort_ba_{false};
  std::atomic<bool> stopping_{false};  // the destructor runs: every BA is cut short
  std::atomic<bool> loop_running_{false};  // loop closing or map merging is working on the map (mapping thread)

  mutable std::mutex mutex_;  // guards the fields below
  MapSnapshotPtr latest_;
  StageTimings timings_;
  std::function<void(const MappingOutput&)> callback_;
  std::size_t keyframes_requested_ = 0;
  std::vector<LoopReport> loops_;
  std::vector<MergeReport> merges_;
  std::size_t maps_started_ = 0, atlas_maps_ = 0;  // copies of local mapping's, under mutex_

  Stage<MappingRequest> mapping_;  // last: its thread uses everything above
};

}  // namespace qdslam
