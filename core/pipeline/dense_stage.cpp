// DenseStage (dense_stage.hpp): plugins from the registry, the incremental densifier, post-processing.
#include "core/pipeline/dense_stage.hpp"

#include <algorithm>
#include <chrono>

#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"

namespace qdslam {

namespace {

std::shared_ptr<const Matcher> make_matcher(PluginRegistry& registry, const DensifyConfig& cfg, const std::string& name,
                                            const PluginParams& params) {
  MatcherSettings settings;
  settings.window = cfg.window;
  return registry.create_matcher(name, settings, params);
}

}  // namespace

DenseStage::DenseStage(const DenseSettings& config, const PinholeCamera& camera, PluginRegistry& registry)
    : enabled_(config.densify.enabled), config_(config), registry_(registry), matcher_name_(config.densify.matcher) {
  if (!enabled_) return;
  densifier_ = std::make_unique<Densifier>(
      config.densify, camera, make_matcher(registry, config.densify, config.densify.matcher, config.densify.matcher_params));
  post_ = std::make_unique<PostProcessor>(config.postprocess, registry);
  if (config.postprocess.tile_voxels > 0.0)
    densifier_->set_update_hook([this](const std::atomic<bool>& interrupt) { background_postprocess(interrupt); });
}

std::shared_ptr<TiledPostProcessor> DenseStage::tiled() {
  if (!densifier_ || config_.postprocess.tile_voxels <= 0.0) return nullptr;
  std::lock_guard lock(mutex_);
  const double voxel = densifier_->voxel_size();
  if (voxel <= 0.0) return nullptr;
  // Tiles follow the fusion's voxel size, which the densifier may still change (it regrids as
  // the map grows): otherwise the tiles would keep the size of whenever the first background
  // update ran, and the final cloud would depend on that moment rather than on the fused cloud.
  if (!tiled_ || tiled_voxel_ != voxel) {
    tiled_ = std::make_shared<TiledPostProcessor>(*post_, config_.postprocess.tile_voxels * voxel,
                                                  config_.postprocess.halo_voxels * voxel);
    tiled_voxel_ = voxel;
  }
  return tiled_;
}

// On the densifier's background thread, when it has no pair waiting: keeps the tiles current so
// that finish() has little left to do. A failing plugin is reported by finish(), not here.
void DenseStage::background_postprocess(const std::atomic<bool>& interrupt) {
  const auto t = tiled();
  if (!t || interrupt) return;
  const PointCloud fused = densifier_->cloud();
  try {
    PostprocessStats stats;
    const auto t0 = std::chrono::steady_clock::now();
    auto out = std::make_shared<const PointCloud>(t->update(fused, &stats, &interrupt));
    if (!interrupt) {
      std::lock_guard lock(mutex_);
      if (tiled_ == t) progress_ = {std::move(out), progress_.version + 1};  // not a tiler a reset dropped
    }
    log().debug("background post-processing: {} of {} tiles redone ({} points) in {:.0f} ms{}", stats.tiles_processed,
                stats.tiles, fused.size(), ms_since(t0), interrupt ? " (interrupted)" : "");
  } catch (const Error& e) {
    log().debug("background post-processing failed (finish() will retry): {}", e.what());
  }
}

DenseStage::~DenseStage() = default;

void DenseStage::add_snapshot(MapSnapshotPtr snapshot) {
  if (!densifier_ || !snapshot) return;
  {
    std::lock_guard lock(mutex_);
    // Another map (the atlas started one, or tracking went back to one): the progress cloud and
    // the tiles are in the old map's frame. A background update still running on the old tiler
    // does not store its result (tiled_ is no longer its tiler).
    if (map_id_ && *map_id_ != snapshot->map_id) {
      tiled_.reset();
      progress_ = {nullptr, progress_.version + 1};
    }
    map_id_ = snapshot->map_id;
  }
  densifier_->add_snapshot(std::move(snapshot));
}

PointCloud DenseStage::current() const { return densifier_ ? densifier_->cloud() : PointCloud{}; }

DenseStage::Progress DenseStage::progress() const {
  std::lock_guard lock(mutex_);
  return progress_;
}

PointCloud DenseStage::finish(const MapSnapshotPtr& final_map, DenseStageReport* report, PointCloud* fused) {
  DenseStageReport r;
  if (!densifier_) {
    if (report) *report = r;
    return {};
  }
  {
    std::lock_guard lock(mutex_);
    r.matcher = matcher_name_;
  }
  r.outlier_filter = post_->outlier_filter();
  r.denoiser = post_->denoiser();
  const auto t0 = std::chrono::steady_clock::now();
  if (final_map) add_snapshot(final_map);
  PointCloud raw = densifier_->finish();
  r.finish_ms = ms_since(t0);
  r.densify = densifier_->stats();
  r.raw_points = raw.size();
  PointCloud out;
  const auto t1 = std::chrono::steady_clock::now();
  try {
    if (const auto t = tiled()) {
      r.tiled = true;
      out = t->update(raw, &r.postprocess);
    } else {
      out = post_->process(raw, &r.postprocess);
    }
  } catch (const Error& e) {
    r.postprocess_error = e.what();
    log().error("post-processing failed, keeping the fused cloud unprocessed: {}", e.what());
    out = raw;
  }
  if (fused) *fused = std::move(raw);
  r.postprocess_ms = ms_since(t1);
  r.final_points = out.size();
  if (const ScalarField* f = out.scalar("interpolated"); f && f->values.size() == out.size())
    r.interpolated_points = static_cast<std::size_t>(std::count(f->values.begin(), f->values.end(), 1.0f));
  if (report) *report = std::move(r);
  return out;
}

HeldOutReport DenseStage::held_out_check(const PointCloud& cloud, double tolerance) const {
  return densifier_ ? densifier_->held_out_check(cloud, tolerance) : HeldOutReport{};
}

void DenseStage::check_quality(const PointCloud& cloud, DenseStageReport& report) const {
  const auto t0 = std::chrono::steady_clock::now();
  try {
    report.quality = held_out_check(cloud);
    report.quality_error.clear();
  } catch (const Error& e) {
    report.quality = {};
    report.quality_error = e.what();
    log().warn("no held-out-view check of the final cloud: {}", e.what());
  }
  report.quality_ms = ms_since(t0);
}

void DenseStage::set_matcher(const std::string& name, const PluginParams& params) {
  if (!densifier_) throw ConfigError("densification is disabled (config key 'densify.enabled' is false)");
  densifier_->set_matcher(make_matcher(registry_, config_.densify, name, params));
  std::lock_guard lock(mutex_);
  matcher_name_ = name;
}

void DenseStage::set_outlier_filter(const std::string& name, const PluginParams& params) {
  if (!post_) throw ConfigError("densification is disabled (config key 'densify.enabled' is false)");
  post_->set_outlier_filter(name, params);
}

void DenseStage::set_denoiser(const std::string& name, const PluginParams& params) {
  if (!post_) throw ConfigError("densification is disabled (config key 'densify.enabled' is false)");
  post_->set_denoiser(name, params);
}

void DenseStage::reset() {
  if (!densifier_) return;
  densifier_->reset();  // waits for its background thread
  std::lock_guard lock(mutex_);
  tiled_.reset();  // the next map fixes its own voxel size
  progress_ = {nullptr, progress_.version + 1};
  map_id_.reset();
}

DensifyStats DenseStage::stats() const { return densifier_ ? densifier_->stats() : DensifyStats{}; }

}  // namespace qdslam
