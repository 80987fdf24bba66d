// The global bundle adjustment after a loop closure or a map merge, in the background. On a map of
// a few hundred keyframes it takes seconds; on the mapping thread it held up every keyframe
// tracking sent meanwhile, or was cut short to let them through. Here it runs on a copy of the map
// on a thread of its own (the Stage "global_ba", niced), local mapping goes on with the live map,
// and the mapping thread applies the result between its requests (apply_finished()):
//   - a keyframe the BA optimised moves by the BA's correction of it (D = T_w_c after the BA x
//     T_w_c before it, a rigid motion of the world), applied to its pose now, so that what local
//     BA changed meanwhile is kept; a keyframe added since follows its nearest ancestor in the
//     spanning tree that the BA optimised (as ORB-SLAM carries a global BA's correction);
//   - a landmark the BA optimised moves by the BA's displacement of it; one added since, with the
//     correction of its reference keyframe (else its first observer); the moved landmarks' normals
//     and distance ranges are refreshed.
// The BA runs without removing outliers: its copy is discarded, and erasing observations the live
// map still uses would have to be replayed there (local BA removes them as it goes). A newer start
// (another loop or merge), drop() (reset, a map switch, the system stopping) or a result for
// another map than the one given to apply_finished() is dropped, never applied.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <unordered_map>

#include "core/base/stage.hpp"
#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"
#include "core/mapping/bundle_adjustment.hpp"

namespace qdslam {

// One applied global BA.
struct GlobalBaOutcome {
  std::uint64_t map_id = 0;
  BundleAdjustmentReport report;
  double cpu_ms = 0;                    // of the BA's thread
  std::size_t keyframes_corrected = 0;  // optimised by the BA
  std::size_t keyframes_followed = 0;   // added since, moved with an ancestor
  std::size_t landmarks_corrected = 0, landmarks_followed = 0;
};

struct GlobalBaStats {
  std::size_t started = 0, applied = 0, aborted = 0, failed = 0;  // failed: the BA gave no result
  double cpu_ms = 0;                                              // the BA thread's, over the run
};

class GlobalBaStage {
 public:
  // `iterations` > 0: of each BA. `nice`: the thread's priority below the other stages'.
  GlobalBaStage(const PinholeCamera& camera, int iterations, int nice);
  ~GlobalBaStage();  // drops a running BA
  GlobalBaStage(const GlobalBaStage&) = delete;
  GlobalBaStage& operator=(const GlobalBaStage&) = delete;

  // Mapping thread: a global BA of a copy of `map` (taken now), after a running one is aborted.
  void start(const Map& map);
  // Mapping thread, between requests: applies a finished BA of `map` (same id, nothing started or
  // aborted since) and returns what it did; nullopt when none is finished or it is for another map.
  std::optional<GlobalBaOutcome> apply_finished(Map& map);
  // Mapping thread: a running BA stops after its current iteration, a finished one is dropped.
  void drop();
  // Started and not yet applied, aborted or failed.
  bool pending() const;
  // Waits until no BA is queued or running (its result, if any, waits for apply_finished()).
  void wait();
  GlobalBaStats stats() const;

 private:
  struct Job;

 public:
  // Its lane and body statistics (the server's status row "global_ba").
  const Stage<Job>& stage() const { return stage_; }

 private:
  struct Job {
    std::uint64_t generation = 0;
    std::uint64_t map_id = 0;
    std::shared_ptr<Map> copy;  // the BA's own; the live map's poses before it, below
    std::shared_ptr<std::unordered_map<KeyframeId, SE3d>> poses_before;
    std::shared_ptr<std::unordered_map<LandmarkId, Eigen::Vector3d>> points_before;
    std::shared_ptr<std::atomic<bool>> stop;
  };
  struct Finished {
    Job job;
    BundleAdjustmentReport report;
    double cpu_ms = 0;
  };
  void run(Job& job);  // the stage's body: on its thread

  PinholeCamera camera_;
  int iterations_;
  mutable std::mutex mutex_;
  std::uint64_t generation_ = 0;             // of the latest start() or drop()
  std::shared_ptr<std::atomic<bool>> stop_;  // the latest start()'s
  std::optional<Finished> finished_;
  bool pending_ = false;
  GlobalBaStats stats_;
  Stage<Job> stage_;  // last: its thread ends before the members it reads go
};

}  // namespace qdslam
