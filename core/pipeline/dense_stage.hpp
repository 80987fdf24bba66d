// The densification and post-processing stages wired in one place, used alike by qdslam-run,
// qdslam-densify and the server: the matcher, outlier filter and denoiser come from the plugin
// registry by config name; keyframe pairs are densified incrementally in the background as map
// snapshots arrive (or all at once by finish()), and the final cloud is post-processed.
// Post-processing is incremental too (postprocess.tile_voxels > 0): a TiledPostProcessor on the
// fusion voxel grid, kept up to date by the densifier's background thread whenever it has no pair
// waiting, so that finish() only redoes the tiles around what the last pairs changed.
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "core/dense/dense_config.hpp"
#include "core/dense/densifier.hpp"
#include "core/dense/postprocess.hpp"

namespace qdslam {

// The two config sections the dense stage takes (SystemConfig's densify and postprocess).
struct DenseSettings {
  DensifyConfig densify;
  PostprocessConfig postprocess;
};

struct DenseStageReport {
  DensifyStats densify;
  PostprocessStats postprocess;
  std::size_t raw_points = 0;     // fused cloud before post-processing
  std::size_t final_points = 0;
  std::size_t interpolated_points = 0;  // of those, placed by hole filling alone (field `interpolated` 1)
  double finish_ms = 0.0;         // finish(): remaining pairs + fusion
  double postprocess_ms = 0.0;    // post-processing in finish() (only the changed tiles when tiled)
  bool tiled = false;             // tiled, incremental post-processing
  std::string matcher, outlier_filter, denoiser;
  std::string postprocess_error;  // a post-processing plugin failed: the cloud is the fused one, unprocessed
  // The held-out-view check of the final cloud (held_out.hpp), filled by check_quality() once the
  // cloud has been delivered (not part of finish_ms / postprocess_ms).
  HeldOutReport quality;
  double quality_ms = 0.0;
  std::string quality_error;  // why there is no check (e.g. a plugin dropped the `keyframe` property)
};

class DenseStage {
 public:
  // Creates the plugins; an unknown or broken plugin or a bad parameter throws ConfigError / Error
  // before anything runs.
  DenseStage(const DenseSettings& config, const PinholeCamera& camera,
             PluginRegistry& registry = PluginRegistry::instance());
  ~DenseStage();
  DenseStage(const DenseStage&) = delete;
  DenseStage& operator=(const DenseStage&) = delete;

  bool enabled() const { return enabled_; }
  // Non-blocking: schedules the newly settled keyframe pairs of `snapshot` in the background.
  void add_snapshot(MapSnapshotPtr snapshot);
  // The fused cloud so far (not post-processed).
  PointCloud current() const;
  // The cloud as the background's last complete post-processing update left it (tiled
  // post-processing, postprocess.tile_voxels > 0), with a number that grows with each such update;
  // null before the first one and after reset() (the number still grows). Costs nothing: the background made it
  // anyway (for finish()), so a server can publish it while the sweep goes on.
  struct Progress {
    std::shared_ptr<const PointCloud> cloud;
    std::uint64_t version = 0;
  };
  Progress progress() const;
  // Densifies what is still pending (after `final_map`, if given), fuses and post-processes.
  // A post-processing plugin that throws leaves the fused cloud unprocessed (logged, and in
  // report->postprocess_error): the reconstruction is not lost to a broken denoiser.
  // `fused`, if given, receives the fused cloud before post-processing.
  PointCloud finish(const MapSnapshotPtr& final_map, DenseStageReport* report = nullptr, PointCloud* fused = nullptr);

  // The held-out-view check of `cloud` against the keyframes fused so far (Densifier::held_out_check);
  // an empty report when densification is off.
  HeldOutReport held_out_check(const PointCloud& cloud, double tolerance = kHeldOutTolerance) const;
  // held_out_check() of finish()'s cloud into report.quality, timed; a cloud that cannot be
  // checked (a plugin dropped its `keyframe` property) leaves the reason in report.quality_error.
  // Separate from finish() so that callers deliver the cloud first.
  void check_quality(const PointCloud& cloud, DenseStageReport& report) const;

  // Run-time plugin switches (the server's commands); on error the old plugin stays.
  void set_matcher(const std::string& name, const PluginParams& params = {});
  void set_outlier_filter(const std::string& name, const PluginParams& params = {});
  void set_denoiser(const std::string& name, const PluginParams& params = {});
  // Starts over: forgets every map's pairs (the densifier keeps those of maps the atlas may
  // return to or merge, Densifier::add_snapshot()).
  void reset();
  DensifyStats stats() const;

 private:
  std::shared_ptr<TiledPostProcessor> tiled();  // created once the fusion voxel size is known
  void background_postprocess(const std::atomic<bool>& interrupt);

  bool enabled_;
  DenseSettings config_;
  PluginRegistry& registry_;
  mutable std::mutex mutex_;  // guards matcher_name_, tiled_ and progress_
  std::string matcher_name_;
  // Declared before the densifier: its background thread (which uses them) stops first.
  std::unique_ptr<PostProcessor> post_;
  std::shared_ptr<TiledPostProcessor> tiled_;
  double tiled_voxel_ = 0.0;  // the voxel size its tiles were cut for
  Progress progress_;         // guarded by mutex_
  std::optional<std::uint64_t> map_id_;  // of the last snapshot (guarded by mutex_)
  std::unique_ptr<Densifier> densifier_;
};

}  // namespace qdslam
