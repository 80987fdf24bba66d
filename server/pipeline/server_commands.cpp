// ServerCommands (see server_commands.hpp).
#include "server/pipeline/server_commands.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>

#include "core/base/log.hpp"
#include "core/base/stage_stats.hpp"
#include "core/io/pcd.hpp"
#include "core/io/ply.hpp"
#include "core/map/map_file.hpp"
#include "server/pipeline/dense_controller.hpp"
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

std::string ServerCommands::resolve_output_path(const std::string& path) const {
  fs::path p(path);
  if (p.is_relative()) p = fs::path(p_.config().output.directory) / p;
  std::error_code ec;
  if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  if (ec) throw IoError("cannot create the folder '" + p.parent_path().string() + "': " + ec.message());
  return p.string();
}

std::string ServerCommands::reset() {
  p_.start_new_map("reset by command");
  if (DenseController* dense = p_.dense()) {
    dense->reset();
    dense->set_active(true);  // a new map is a new exploration
    p_.sink().dense_cloud(p_.last_stamp(), std::make_shared<PointCloud>());
  }
  return "map and dense cloud reset; tracking starts over";
}

std::string ServerCommands::finish_exploration() {
  std::lock_guard finish_lock(finish_mutex_);
  const MapSnapshotPtr map = p_.settled_map();
  const double stamp = p_.last_stamp();
  if (map) p_.publish_snapshot(map);
  DenseController* dense = p_.dense();
  if (!dense) {
    p_.set_exploration_finished(true);
    return "exploration finished; densification is disabled (slam.densify.enabled: false), the sparse map (" +
           std::to_string(map ? map->landmarks.size() : 0) + " points) is published";
  }
  dense->set_active(false);
  if (map) dense->add_snapshot(map, true);
  const DenseResult r = dense->finish();
  p_.add_postprocess_time(r.postprocess_ms);
  p_.sink().dense_cloud(stamp, r.cloud);
  const auto last_frame = p_.last_frame_time();
  const std::string when =
      last_frame == std::chrono::steady_clock::time_point{}
          ? std::string("(no frame tracked yet)")
          : std::to_string(static_cast<long long>(std::llround(
                std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - last_frame).count()))) +
                " ms after the last tracked frame";
  // Checked once the cloud is on its way: subscribers do not wait for the check.
  const DenseStageReport q = dense->check_quality(*r.cloud);
  p_.set_exploration_finished(true, r.cloud->size(), q.quality_error.empty() ? &q.quality : nullptr);
  // At once rather than at the next status period: a subscriber that tells the final cloud from
  // the growing ones by the status (qdslam-record --until-final) learns it before a finite run exits.
  p_.sink().status(p_.status());
  // The noise scale tells the OR engineer how far the recording's depths disagreed beyond what
  // their geometry predicts (compression, calibration, motion): the fusion widened its bound so much.
  // The held-out-view check, how well the cloud agrees with keyframes that did not create its points.
  // And how long the OR waited for it: since the last tracked frame, and how far the published
  // cloud lagged the camera meanwhile (docs/server.md, the status row dense_lag).
  std::vector<double> lag = r.densify.delivered_lag_ms();
  const double lag_p50 = percentile(lag, 0.5), lag_p99 = percentile(lag, 0.99);
  char buf[640];
  std::snprintf(buf, sizeof buf,
                "exploration finished: dense cloud of %zu points published %s "
                "(%zu pairs, %zu of them left to the end; final densification %.0f ms, post-processing %.0f ms: "
                "%zu outliers removed, denoiser %s; cloud lag behind the camera p50 %.0f ms, p99 %.0f ms; depth noise "
                "scale %.1f, max %.1f",
                r.cloud->size(), when.c_str(), r.densify.pairs_done, r.densify.finish_pairs, r.finish_ms,
                r.postprocess_ms, r.postprocess.outliers_removed, r.postprocess.denoiser.c_str(), lag_p50, lag_p99,
                r.densify.noise_scale_median, r.densify.noise_scale_max);
  std::string reply = buf;
  if (q.quality_error.empty()) {
    std::snprintf(buf, sizeof buf,
                  "; held-out views: %.1f %% of the pixels within 1 %% of depth, median difference %.2f %%, "
                  "%.1f %% of the view covered)",
                  100.0 * q.quality.agreeing_fraction, 100.0 * q.quality.median_relative, 100.0 * q.quality.coverage);
    reply += buf;
  } else {
    reply += "; no held-out-view check: " + q.quality_error + ")";
  }
  if (!r.postprocess_error.empty())
    reply += "; post-processing failed, the cloud is the fused one, unprocessed: " + r.postprocess_error;
  return reply;
}

std::string ServerCommands::start_densification() {
  DenseController* dense = p_.dense();
  if (!dense) throw Error("densification is disabled (slam.densify.enabled: false); restart with it enabled");
  dense->set_active(true);
  if (const MapSnapshotPtr map = p_.current_map()) dense->add_snapshot(map);
  p_.set_exploration_finished(false);
  return "densification started";
}

std::string ServerCommands::stop_densification() {
  DenseController* dense = p_.dense();
  if (!dense) throw Error("densification is disabled (slam.densify.enabled: false)");
  dense->set_active(false);
  return "densification stopped (pairs already scheduled finish; finish_exploration still densifies what is pending)";
}

std::string ServerCommands::save_map(const std::string& path) {
  const std::string target = resolve_output_path(path);
  // Copied between two frames with mapping idle (consistent), written unlocked.
  const std::shared_ptr<const Map> copy = p_.copy_of_map();
  if (!copy) throw Error("there is no map to save yet (tracking has not initialised)");
  ::qdslam::save_map(target, *copy, p_.intrinsics(), "qdslam-server");
  return "map saved to " + target + " (" + std::to_string(copy->keyframe_count()) + " keyframes, " +
         std::to_string(copy->landmark_count()) + " landmarks)";
}

std::string ServerCommands::save_cloud(const std::string& path) {
  const std::string ext = lower_extension(path);
  if (ext != ".ply" && ext != ".pcd") {
    throw Error("save_cloud '" + path + "': the file must end in .ply or .pcd");
  }
  DenseController* dense = p_.dense();
  if (!dense) throw Error("densification is disabled (slam.densify.enabled: false): there is no dense cloud");
  std::shared_ptr<const PointCloud> cloud = dense->final_cloud();
  const bool final = cloud != nullptr;
  if (!cloud) cloud = std::make_shared<const PointCloud>(dense->current_cloud());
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

std::string ServerCommands::set_matcher(const std::string& name) {
  DenseController* dense = p_.dense();
  if (!dense) throw Error("densification is disabled (slam.densify.enabled: false)");
  dense->set_matcher(name);
  p_.update_config([&](ServerConfig& c) { c.slam.densify.matcher = name; });
  return "matcher '" + name + "' is used for pairs densified from now on";
}

std::string ServerCommands::set_denoiser(const std::string& name) {
  DenseController* dense = p_.dense();
  if (!dense) throw Error("densification is disabled (slam.densify.enabled: false)");
  dense->set_denoiser(name);
  p_.update_config([&](ServerConfig& c) { c.slam.postprocess.denoiser = name; });
  return "denoiser '" + name + "' is used by the next post-processing";
}

std::string ServerCommands::effective_config() const { return print_server_config(p_.config()); }

std::vector<std::string> ServerCommands::save_on_exit() {
  const OutputConfig out = p_.config().output;
  std::vector<std::string> written;
  if (out.save_map_on_exit) {
    try {
      written.push_back(save_map("map.qdmap"));
    } catch (const std::exception& e) {
      log().error("save_map_on_exit: {}", e.what());
    }
  }
  if (out.save_cloud_on_exit && p_.dense()) {
    try {
      written.push_back(save_cloud("dense_cloud." + out.cloud_format));
    } catch (const std::exception& e) {
      log().error("save_cloud_on_exit: {}", e.what());
    }
  }
  return written;
}

std::string ServerCommands::reload(const ServerConfig& fresh) {
  const ServerConfig current = p_.config();
  DenseController* dense = p_.dense();
  std::vector<std::string> applied, restart;
  // The plugins first: they are the part that can fail, and a failed reload changes nothing.
  if (dense && (!same_yaml(fresh.slam.densify, current.slam.densify) ||
                !same_yaml(fresh.slam.postprocess, current.slam.postprocess))) {
    applied.push_back(dense->reload({fresh.slam.densify, fresh.slam.postprocess}));
  }
  if (fresh.slam.log_level != current.slam.log_level) {
    set_log_level(fresh.slam.log_level);
    applied.push_back("slam.log_level = " + fresh.slam.log_level);
  }
  if (!dense && fresh.slam.densify.enabled) restart.push_back("slam.densify.enabled");
  if (!same_yaml(fresh.output, current.output)) applied.push_back("output");
  if (fresh.transport.status_period_ms != current.transport.status_period_ms) {
    applied.push_back("transport.status_period_ms");
  }
  if (fresh.transport.dense_update_period_ms != current.transport.dense_update_period_ms) {
    applied.push_back("transport.dense_update_period_ms");
  }
  TransportConfig t1 = fresh.transport, t0 = current.transport;
  t1.status_period_ms = t0.status_period_ms;
  t1.dense_update_period_ms = t0.dense_update_period_ms;
  if (!same_yaml(t1, t0)) restart.push_back("transport");
  if (!same_yaml(fresh.source, current.source)) restart.push_back("source");
  if (!same_yaml(fresh.pipeline, current.pipeline)) restart.push_back("pipeline");
  const bool slam_changed = !same_yaml(fresh.slam.preprocess, current.slam.preprocess) ||
                            !same_yaml(fresh.slam.features, current.slam.features) ||
                            !same_yaml(fresh.slam.tracking, current.slam.tracking) ||
                            !same_yaml(fresh.slam.mapping, current.slam.mapping);
  // Safe parts now; tracking / mapping settings are kept for the next reset, which builds the
  // SLAM system from them. Source and transport keep their running values until a restart.
  p_.update_config([&](ServerConfig& c) {
    c.slam = fresh.slam;
    c.slam.densify.enabled = current.slam.densify.enabled;
    c.output = fresh.output;
    c.transport.status_period_ms = fresh.transport.status_period_ms;
    c.transport.dense_update_period_ms = fresh.transport.dense_update_period_ms;
  });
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
