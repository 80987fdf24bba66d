// qdslam-densify map / compare: densify a saved SLAM map (no new SLAM run needed for a plugin
// experiment), and compare several plugin configurations on the same map against a reference mesh.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/eval/alignment.hpp"
#include "core/eval/cloud_eval.hpp"
#include "core/eval/trajectory_eval.hpp"
#include "core/io/ply.hpp"
#include "core/io/stereo_pair.hpp"
#include "core/io/tum.hpp"
#include "core/map/map_file.hpp"
#include "core/pipeline/dense_stage.hpp"
#include "densify_modes.hpp"

namespace qdslam::densify_tool {

namespace fs = std::filesystem;

namespace {

struct DenseRun {
  PointCloud cloud;
  DenseStageReport report;
  double total_s = 0.0;
};

DenseRun densify_snapshot(const MapSnapshotPtr& snapshot, const CameraIntrinsics& camera, SystemConfig config,
                          bool postprocess) {
  if (!postprocess) {
    config.postprocess.outlier_filter = "none";
    config.postprocess.denoiser = "none";
  }
  config.densify.enabled = true;
  const auto t0 = std::chrono::steady_clock::now();
  DenseStage stage({config.densify, config.postprocess}, PinholeCamera(camera));
  DenseRun run;
  run.cloud = stage.finish(snapshot, &run.report);
  run.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return run;
}

nlohmann::json report_json(const DenseRun& r) {
  return {{"matcher", r.report.matcher},
          {"outlier_filter", r.report.outlier_filter},
          {"denoiser", r.report.denoiser},
          {"pairs", r.report.densify.pairs_done},
          {"pairs_without_points", r.report.densify.pairs_failed},
          {"seeds", r.report.densify.seeds},
          {"propagated", r.report.densify.propagated},
          {"fused_points", r.report.raw_points},
          {"points", r.report.final_points},
          {"interpolated_points", r.report.interpolated_points},
          {"feature_ms_total", r.report.densify.feature_ms},
          {"propagation_ms_total", r.report.densify.propagation_ms},
          {"fusion_ms_total", r.report.densify.fusion_ms},
          {"densify_s", r.report.finish_ms / 1000.0},
          {"postprocess_s", r.report.postprocess_ms / 1000.0},
          {"total_s", r.total_s},
          {"postprocess_error", r.report.postprocess_error}};
}

Trajectory keyframe_poses(const MapSnapshot& s) {
  Trajectory t;
  for (KeyframeId id : s.keyframe_order) {
    const auto* kv = s.keyframe(id);
    if (kv && kv->frame) t.push_back({kv->frame->timestamp, kv->T_w_c});
  }
  return t;
}

// Maps saved by a run without densification keep no keyframe images (TrackerConfig::keep_images).
void require_images(const MapSnapshot& snapshot, const std::string& path) {
  for (const auto& [id, kf] : snapshot.keyframes)
    if (kf.frame && !kf.frame->gray.empty()) return;
  throw InputError("map '" + path + "': its keyframes carry no images to densify (it was saved by a run " +
                   "with densification off, densify.enabled: false / --no-dense); save the map from a run " +
                   "with densification on");
}

}  // namespace

int run_map(const MapOptions& opt) {
  const SystemConfig config = load_config_or_default(opt.config);
  set_log_level(config.log_level);
  const LoadedMap loaded = load_map(opt.map);
  const MapSnapshotPtr snapshot = loaded.map->snapshot();
  log().info("map '{}': {} keyframes, {} landmarks", opt.map, snapshot->keyframes.size(), snapshot->landmarks.size());
  require_images(*snapshot, opt.map);
  const DenseRun run = densify_snapshot(snapshot, loaded.camera, config, !opt.no_postprocess);
  write_cloud(opt.output, run.cloud);
  const nlohmann::json j = report_json(run);
  if (!opt.json.empty()) std::ofstream(opt.json) << j.dump(2) << "\n";
  std::cout << "map: " << run.report.densify.pairs_done << " keyframe pairs, " << run.report.raw_points
            << " fused points, " << run.cloud.size() << " after post-processing (" << run.report.interpolated_points
            << " interpolated), " << std::fixed
            << std::setprecision(2) << run.total_s << " s -> " << opt.output << "\n";
  if (!run.report.postprocess_error.empty()) std::cerr << "post-processing failed: " << run.report.postprocess_error << "\n";
  return 0;
}

int run_compare(const CompareOptions& opt) {
  const LoadedMap loaded = load_map(opt.map);
  const MapSnapshotPtr snapshot = loaded.map->snapshot();
  require_images(*snapshot, opt.map);
  const TriangleMesh mesh = read_ply_mesh(opt.reference);

  CloudEvalOptions eval;
  eval.alignment = parse_cloud_alignment(opt.align);
  eval.min_views = opt.min_views;
  if (opt.coverage_distance > 0.0) eval.coverage_distance = opt.coverage_distance;
  if (!opt.groundtruth.empty()) {
    const TrajectoryEvalResult te = evaluate_trajectory(keyframe_poses(*snapshot), read_tum(opt.groundtruth));
    eval.initial = te.alignment;
    log().info("map -> mesh from {} keyframe poses: scale {:.4f}, keyframe ATE {:.3f}% of the path", te.matched,
               te.alignment.s, te.ate_rmse_percent);
  } else if (!opt.transform.empty()) {
    const SE3d T = read_rigid_4x4(opt.transform);
    eval.initial.R = T.rotation();
    eval.initial.t = T.translation();
  }
  if (!opt.output_dir.empty()) fs::create_directories(opt.output_dir);

  nlohmann::json table = nlohmann::json::array();
  std::cout << std::left << std::setw(28) << "config" << std::right << std::setw(10) << "points" << std::setw(11)
            << "densify s" << std::setw(9) << "post s" << std::setw(11) << "RMSE" << std::setw(11) << "median"
            << std::setw(10) << "coverage" << "\n";
  for (std::size_t i = 0; i < opt.configs.size(); ++i) {
    const std::string& path = opt.configs[i];
    const SystemConfig config = path == "default" ? SystemConfig{} : load_system_config(path);
    nlohmann::json row;
    row["config"] = path;
    const DenseRun run = densify_snapshot(snapshot, loaded.camera, config, true);
    row.update(report_json(run));
    if (!opt.output_dir.empty()) {
      const std::string out = (fs::path(opt.output_dir) / ("cloud_" + std::to_string(i) + ".ply")).string();
      write_cloud(out, run.cloud);
      row["cloud"] = out;
    }
    std::cout << std::left << std::setw(28) << fs::path(path).filename().string() << std::right << std::setw(10)
              << run.cloud.size() << std::fixed << std::setprecision(2) << std::setw(11) << run.report.finish_ms / 1000.0
              << std::setw(9) << run.report.postprocess_ms / 1000.0;
    try {
      const CloudEvalResult r = evaluate_cloud(run.cloud, mesh, eval);
      row["rmse"] = r.distance.rmse;
      row["median"] = r.distance.median;
      row["rmse_below_p85"] = r.rmse_below_p85;
      row["fraction_within"] = r.fraction_within;
      row["coverage"] = r.coverage.fraction;
      std::cout << std::setprecision(4) << std::setw(11) << r.distance.rmse << std::setw(11) << r.distance.median
                << std::setprecision(3) << std::setw(10) << r.coverage.fraction << "\n";
    } catch (const Error& e) {
      row["eval_error"] = e.what();
      std::cout << "   not evaluated: " << e.what() << "\n";
    }
    table.push_back(row);
  }
  if (!opt.json.empty()) std::ofstream(opt.json) << table.dump(2) << "\n";
  return 0;
}

}  // namespace qdslam::densify_tool
