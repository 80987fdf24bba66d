// ServerPipeline's command side: what rt/<ns>/command and SIGHUP do to a running server
// (see server_pipeline.hpp and commands.hpp).
#include <algorithm>
#include <filesystem>

#include "core/base/log.hpp"
#include "core/io/pcd.hpp"
#include "core/io/ply.hpp"
#include "core/map/map_file.hpp"
#include "server/pipeline/dense_stage.hpp"
#include "server/pipeline/server_pipeline.hpp"

namespace qdslam::server {
namespace fs = std::filesystem;
namespace {

std::string lower_extension(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

template <class T>
bool same_yaml(const T& a, const T& b) {
  return config_to_yaml(a) == config_to_yaml(b);
}

}  // namespace

std::string ServerPipeline::resolve_output_path(const std::string& path) const {
  fs::path p(path);
  if (p.is_relative()) {
    std::lock_guard lock(config_mutex_);
    p = fs::path(config_.output.directory) / p;
  }
  std::error_code ec;
  if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  if (ec) throw IoError("cannot create the folder '" + p.parent_path().string() + "': " + ec.message());
  return p.string();
}

std::string ServerPipeline::reset() {
  {
    std::lock_guard lock(slam_mutex_);
    make_slam();
  }
  if (dense_) {
    dense_->reset();
    dense_->set_active(true);  // a new map is a new exploration
  }
  {
    std::lock_guard lock(state_mutex_);
    keyframes_ = 0;
    sparse_points_ = 0;
    dense_points_ = 0;
    exploration_finished_ = false;
    tracking_state_ = "NOT_INITIALIZED";
    tracking_reason_ = "reset by command";
  }
  // Subscribers see the reset: the transient-local clouds and the keyframe path are emptied.
  const double stamp = [&] {
    std::lock_guard lock(state_mutex_);
    return last_stamp_;
  }();
  lane_->post(0, [this, stamp] {
    sink_.keyframes(stamp, {});
    sink_.sparse_map(stamp, std::make_shared<PointCloud>());
  });
  if (dense_) sink_.dense_cloud(stamp, std::make_shared<PointCloud>());
  return "map and dense cloud reset; tracking starts over";
}

std::string ServerPipeline::finish_exploration() { return finish_exploration_impl(); }

std::string ServerPipeline::finish_exploration_impl() {
  std::lock_guard finish_lock(finish_mutex_);
  MapSnapshotPtr map;
  {
    // Mapping settles the last keyframes first; tracking waits for that (one local BA at most).
    std::lock_guard lock(slam_mutex_);
    slam_->flush();
    map = slam_->map();
  }
  double stamp;
  {
    std::lock_guard lock(state_mutex_);
    stamp = last_stamp_;
  }
  if (map) lane_->post(0, [this, map] { publish_map(map); });
  if (!dense_) {
    std::lock_guard lock(state_mutex_);
    exploration_finished_ = true;
    return "exploration finished; densification is disabled (slam.densify.enabled: false), the sparse map (" +
           std::to_string(map ? map->landmarks.size() : 0) + " points) is published";
  }
  dense_->set_active(false);
  if (map) dense_->add_snapshot(map, true);
  const DenseResult r = dense_->finish();
  postprocess_stats_.add_latency(r.postprocess_ms);
  postprocess_stats_.add_processed();
  sink_.dense_cloud(stamp, r.cloud);
  {
    std::lock_guard lock(state_mutex_);
    dense_points_ = r.cloud->size();
    exploration_finished_ = true;
  }
  // The noise scale tells the OR engineer how far the recording's depths disagreed beyond what
  // their geometry predicts (compression, calibration, motion): the fusion widened its bound so much.
  char buf[320];
  std::snprintf(buf, sizeof buf,
                "exploration finished: dense cloud of %zu points published (%zu pairs; final densification %.0f ms, "
                "post-processing %.0f ms: %zu outliers removed, denoiser %s; depth noise scale %.1f, max %.1f)",
                r.cloud->size(), r.densify.pairs_done, r.finish_ms, r.postprocess_ms, r.postprocess.outliers_removed,
                r.postprocess.denoiser.c_str(), r.densify.noise_scale_median, r.densify.noise_scale_max);
  if (!r.postprocess_error.empty())
    return std::string(buf) + "; post-processing failed, the cloud is the fused one, unprocessed: " + r.postprocess_error;
  return buf;
}

std::string ServerPipeline::start_densification() {
  if (!dense_) throw Error("densification is disabled (slam.densify.enabled: false); restart with it enabled");
  dense_->set_active(true);
  MapSnapshotPtr map;
  {
    std::lock_guard lock(slam_mutex_);
    map = slam_->map();
  }
  if (map) dense_->add_snapshot(map);
  std::lock_guard lock(state_mutex_);
  exploration_finished_ = false;
  return "densification started";
}

std::string ServerPipeline::stop_densification() {
  if (!dense_) throw Error("densification is disabled (slam.densify.enabled: false)");
  dense_->set_active(false);
  return "densification stopped (pairs already scheduled finish; finish_exploration still densifies what is pending)";
}

std::string ServerPipeline::save_map(const std::string& path) {
  const std::string target = resolve_output_path(path);
  std::shared_ptr<const Map> copy;
  {
    // Between two frames and with mapping idle, the map is consistent: copy it, write it unlocked.
    std::lock_guard lock(slam_mutex_);
    slam_->flush();
    auto map = slam_->owned_map();
    if (!map || map->keyframe_count() == 0) throw Error("there is no map to save yet (tracking has not initialised)");
    copy = std::make_shared<const Map>(*map);
  }
  ::qdslam::save_map(target, *copy, intrinsics_, "qdslam-server");
  return "map saved to " + target + " (" + std::to_string(copy->keyframe_count()) + " keyframes, " +
         std::to_string(copy->landmark_count()) + " landmarks)";
}

std::string ServerPipeline::save_cloud(const std::string& path) {
  const std::string ext = lower_extension(path);
  if (ext != ".ply" && ext != ".pcd") {
    throw Error("save_cloud '" + path + "': the file must end in .ply or .pcd");
  }
  if (!dense_) throw Error("densification is disabled (slam.densify.enabled: false): there is no dense cloud");
  std::shared_ptr<const PointCloud> cloud = dense_->final_cloud();
  const bool final = cloud != nullptr;
  if (!cloud) cloud = std::make_shared<const PointCloud>(dense_->current_cloud());
  if (cloud->empty()) throw Error("the dense cloud is empty (no keyframe pair has been densified yet)");
  const std::string target = resolve_output_path(path);
  if (ext == ".ply") {
    write_ply(target, *cloud, PlyFormat::kBinary);
  } else {
    write_pcd(target, *cloud, PcdFormat::kBinary);
  }
  return std::to_string(cloud->size()) + " points written to " + target +
         (final ? " (post-processed cloud of finish_exploration)" : " (incremental cloud, not post-processed)");
}

std::string ServerPipeline::set_matcher(const std::string& name) {
  if (!dense_) throw Error("densification is disabled (slam.densify.enabled: false)");
  dense_->set_matcher(name);
  std::lock_guard lock(config_mutex_);
  config_.slam.densify.matcher = name;
  return "matcher '" + name + "' is used for pairs densified from now on";
}

std::string ServerPipeline::set_denoiser(const std::string& name) {
  if (!dense_) throw Error("densification is disabled (slam.densify.enabled: false)");
  dense_->set_denoiser(name);
  std::lock_guard lock(config_mutex_);
  config_.slam.postprocess.denoiser = name;
  return "denoiser '" + name + "' is used by the next post-processing";
}

std::string ServerPipeline::effective_config() const {
  std::lock_guard lock(config_mutex_);
  return print_server_config(config_);
}

std::vector<std::string> ServerPipeline::save_on_exit() {
  OutputConfig out;
  {
    std::lock_guard lock(config_mutex_);
    out = config_.output;
  }
  std::vector<std::string> written;
  if (out.save_map_on_exit) {
    try {
      written.push_back(save_map("map.qdmap"));
    } catch (const std::exception& e) {
      log().error("save_map_on_exit: {}", e.what());
    }
  }
  if (out.save_cloud_on_exit && dense_) {
    try {
      written.push_back(save_cloud("dense_cloud." + out.cloud_format));
    } catch (const std::exception& e) {
      log().error("save_cloud_on_exit: {}", e.what());
    }
  }
  return written;
}

std::string ServerPipeline::reload(const ServerConfig& fresh) {
  ServerConfig current;
  {
    std::lock_guard lock(config_mutex_);
    current = config_;
  }
  std::vector<std::string> applied, restart;
  // The plugins first: they are the part that can fail, and a failed reload changes nothing.
  if (dense_ && (!same_yaml(fresh.slam.densify, current.slam.densify) ||
                 !same_yaml(fresh.slam.postprocess, current.slam.postprocess))) {
    applied.push_back(dense_->reload(fresh.slam));
  }
  if (fresh.slam.log_level != current.slam.log_level) {
    set_log_level(fresh.slam.log_level);
    applied.push_back("slam.log_level = " + fresh.slam.log_level);
  }
  if (!dense_ && fresh.slam.densify.enabled) restart.push_back("slam.densify.enabled");
  if (!same_yaml(fresh.output, current.output)) applied.push_back("output");
  if (fresh.transport.status_period_ms != current.transport.status_period_ms) {
    applied.push_back("transport.status_period_ms");
  }
  TransportConfig t1 = fresh.transport, t0 = current.transport;
  t1.status_period_ms = t0.status_period_ms;
  if (!same_yaml(t1, t0)) restart.push_back("transport");
  if (!same_yaml(fresh.source, current.source)) restart.push_back("source");
  if (!same_yaml(fresh.pipeline, current.pipeline)) restart.push_back("pipeline");
  const bool slam_changed = !same_yaml(fresh.slam.preprocess, current.slam.preprocess) ||
                            !same_yaml(fresh.slam.features, current.slam.features) ||
                            !same_yaml(fresh.slam.tracking, current.slam.tracking) ||
                            !same_yaml(fresh.slam.mapping, current.slam.mapping);
  {
    std::lock_guard lock(config_mutex_);
    // Safe parts now; tracking / mapping settings are kept for the next reset, which builds the
    // SLAM system from them. Source and transport keep their running values until a restart.
    config_.slam = fresh.slam;
    config_.slam.densify.enabled = current.slam.densify.enabled;
    config_.output = fresh.output;
    config_.transport.status_period_ms = fresh.transport.status_period_ms;
  }
  std::string msg = applied.empty() ? "nothing to apply" : "applied:";
  for (std::size_t i = 0; i < applied.size(); ++i) msg += (i ? "; " : " ") + applied[i];
  if (slam_changed) msg += "; tracking/mapping/feature/pre-processing changes take effect at the next reset command";
  if (!restart.empty()) {
    msg += "; needs a restart (kept as running):";
    for (const auto& r : restart) msg += " " + r;
  }
  return msg;
}

}  // namespace qdslam::server
