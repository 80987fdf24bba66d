// The dense side of the server: qdslam::DenseStage (core/pipeline: incremental densification of
// settled keyframe pairs in the background, tiled incremental post-processing, the plugins) made
// safe to share between the mapping thread, the command topic and SIGHUP: an active flag (start /
// stop densification), one finish() at a time, the last final cloud, reset to a fresh stage that
// picks up reloaded settings, and reload() saying what changed.
// All methods are thread-safe; add_snapshot() never blocks (it is called on the mapping thread).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>

#include "core/dense/plugin_registry.hpp"
#include "core/geometry/camera.hpp"
#include "core/pipeline/dense_stage.hpp"

namespace qdslam::server {

struct DenseResult {
  std::shared_ptr<const PointCloud> cloud;  // post-processed
  DensifyStats densify;
  PostprocessStats postprocess;
  std::chrono::steady_clock::time_point started{};  // when finish() began (after any finish() before it)
  double finish_ms = 0.0;         // remaining pairs + fusion
  double postprocess_ms = 0.0;    // post-processing in finish() (only the changed tiles when tiled)
  std::string postprocess_error;  // a post-processing plugin failed: the cloud is the fused one
};

class DenseController {
 public:
  // Creates the matcher and both post-processing plugins: an unknown or broken plugin or a bad
  // plugin parameter throws ConfigError / Error here, before the server starts.
  DenseController(const DenseSettings& config, const PinholeCamera& camera, PluginRegistry& registry);
  ~DenseController();

  // Hands a new map snapshot to the densifier when densification is active (or when forced:
  // the final snapshot of finish_exploration); never blocks.
  void add_snapshot(MapSnapshotPtr snapshot, bool even_if_inactive = false);
  void set_active(bool active) { active_ = active; }
  bool active() const { return active_; }

  // Densifies what is still pending, fuses and post-processes: the final cloud of the sweep.
  // Serialised: a second call waits for the first.
  DenseResult finish();
  // The held-out-view check of a finished cloud (DenseStage::check_quality): quality, quality_ms,
  // quality_error of the report.
  DenseStageReport check_quality(const PointCloud& cloud) const;
  // The last finished (post-processed) cloud, or null before the first finish() since a reset.
  std::shared_ptr<const PointCloud> final_cloud() const;
  // The densifier's current fused cloud (not post-processed).
  PointCloud current_cloud() const;
  // A progressive cloud while the sweep goes on: when the background's post-processed cloud
  // (DenseStage::progress) is newer than `version`, calls `publish` with it and moves `version`
  // on; returns whether it did. Never during or after finish() (until reset()): a progressive
  // cloud published after the final one would replace it at subscribers that keep the latest.
  // `publish` runs under the lock finish() takes, so it must not block (the sinks' lanes do not).
  bool publish_progress(std::uint64_t& version, const std::function<void(std::shared_ptr<const PointCloud>)>& publish);
  DensifyStats stats() const;
  // The latest post-processing measurements (zeros before the first finish()).
  PostprocessStats last_postprocess() const;
  // The last finish()'s result without its cloud (default before the first finish() since a reset).
  DenseResult last_finish() const;

  // A new map: forget every pair and the final cloud.
  void reset();
  // Throw ConfigError for an unknown plugin (the old one stays).
  void set_matcher(const std::string& name);
  void set_denoiser(const std::string& name);
  // SIGHUP: matcher (for pairs scheduled from now on) and post-processing settings / plugins.
  // Returns what changed; throws like the constructor (the old settings stay).
  std::string reload(const DenseSettings& config);
  std::string matcher() const;
  std::string denoiser() const;

 private:
  std::shared_ptr<qdslam::DenseStage> stage() const;

  PluginRegistry& registry_;
  DenseSettings config_;  // guarded by mutex_ (matcher and postprocess parts change at run time)
  PinholeCamera camera_;
  std::atomic<bool> active_{true};
  mutable std::mutex mutex_;  // guards the pointers (replaced by reset / reload) and the fields below
  // Shared so that a call in progress keeps the stage it started with when reset() replaces it.
  std::shared_ptr<qdslam::DenseStage> stage_;
  std::mutex finish_mutex_;  // one finish() at a time; reset() waits for it
  std::shared_ptr<const PointCloud> final_;
  DenseResult last_finish_;  // without the cloud
};

}  // namespace qdslam::server
