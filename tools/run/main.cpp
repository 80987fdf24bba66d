// qdslam-run: runs the SLAM stages over a recorded data set (synthetic, TUM-style folder, KITTI,
// video) in deterministic sequential mode or threaded real-time mode, and writes the trajectory of
// every tracked frame (and, back-filled against the final map, of the frames tracking missed), the
// keyframes, the sparse map, the map file and a JSON summary.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <thread>
#include <tuple>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/base/stage_clock.hpp"
#include "core/eval/trajectory_eval.hpp"
#include "core/io/calibration.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/mcap_recording.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "core/map/map_file.hpp"
#include "core/mapping/self_calibration.hpp"
#include "core/pipeline/backfill.hpp"
#include "core/pipeline/dense_stage.hpp"
#include "core/pipeline/refined_trajectory.hpp"
#include "core/pipeline/slam_system.hpp"
#include "run_outputs.hpp"
#include "tools/common/densify_json.hpp"

namespace fs = std::filesystem;
using namespace qdslam;

namespace {

struct Options {
  std::string dataset, format = "auto", config, calibration, output, mode = "sequential", load_map, mcap;
  std::size_t max_frames = 0, start_frame = 0;
  bool realtime = false, quiet = false, localization_only = false, no_dense = false, no_backfill = false;
  bool refine_calibration = false;
  double fps = kDefaultFrameRate;  // --realtime pace of a recording without a rate
};

// Poses for the frames without a live one, localised against the final map: the data set is read
// a second time, and only the frames of the gaps are processed. A leading gap (before
// initialisation) runs backwards, so its frames are held until its end is reached.
struct Backfilled {
  Trajectory poses;                   // in the order they were localised
  std::vector<std::size_t> frames;    // their frame indices
  std::size_t attempted = 0;
};

Backfilled backfill(const Options& opt, const SystemConfig& config, const PinholeCamera& camera,
                    const MapSnapshotPtr& map, const std::vector<bool>& posed) {
  Backfilled r;
  const auto gaps = backfill_gaps(posed);
  if (gaps.empty()) return r;
  std::vector<int> gap_of(posed.size(), -1);
  for (std::size_t g = 0; g < gaps.size(); ++g)
    for (std::size_t i : gaps[g].frames) gap_of[i] = static_cast<int>(g);
  for (const auto& g : gaps) r.attempted += g.frames.size();
  if (!opt.quiet)
    log().info("back-filling {} frames without a live pose in {} gaps against the final map", r.attempted, gaps.size());
  Backfiller filler(config, camera, map);
  auto source = open_dataset(opt.dataset, parse_dataset_format(opt.format));
  const cv::Mat mask = source->fov_mask();
  std::vector<Frame> held;  // the leading gap, localised once its last frame is read
  int current = -1;
  auto add = [&](const Frame& f) {
    const int g = gap_of[f.index];
    if (g != current) {
      filler.start_gap();
      current = g;
    }
    if (auto T = filler.localize(f.image, f.index + opt.start_frame, mask)) {
      r.poses.push_back({f.timestamp, *T});
      r.frames.push_back(f.index + opt.start_frame);
    }
  };
  // Held frames are decoded images: a leading gap longer than this is localised forwards instead.
  constexpr std::size_t kMaxHeldFrames = 300;
  const auto& lead = gaps.front().frames;
  const bool leading_reversed = lead.size() > 1 && lead.front() > lead.back() && lead.size() <= kMaxHeldFrames;
  // Only the gaps' frames are decoded: the others are skipped unread.
  skip_frames(*source, opt.start_frame);
  std::size_t end = 0;  // one past the last frame in a gap
  for (std::size_t i = 0; i < posed.size(); ++i)
    if (gap_of[i] >= 0) end = i + 1;
  for (std::size_t i = 0; i < end; ++i) {
    if (gap_of[i] < 0) {
      if (!source->skip()) break;
      continue;
    }
    auto frame = source->next();
    if (!frame) break;
    frame->index = i;  // posed[] and the gaps count from the first frame of the run
    if (leading_reversed && gap_of[frame->index] == 0) {
      held.push_back(std::move(*frame));
      if (held.size() == gaps.front().frames.size()) {
        for (auto it = held.rbegin(); it != held.rend(); ++it) add(*it);
        held.clear();
      }
      continue;
    }
    add(*frame);
  }
  return r;
}

void check_frame_size(const Options& opt, const cv::Mat& image, const PinholeCamera& camera) {
  if (image.cols != camera.width() || image.rows != camera.height()) {
    throw InputError("the frames of '" + opt.dataset + "' are " + std::to_string(image.cols) + "x" +
                     std::to_string(image.rows) + " but the calibration is for " + std::to_string(camera.width()) +
                     "x" + std::to_string(camera.height()));
  }
}

// --refine-calibration: sparse SLAM passes over the recording (sequential, without densification),
// each estimating the intrinsics from its map (core/mapping/self_calibration.hpp) and handing them
// to the next, until a pass changes them by less than mapping.self_calibration's bounds. A map built
// with a wrong calibration has lost the observations that calibration made outliers, which pulls
// an estimate towards it: the passes rebuild the map each time instead of adjusting one map further.
struct RefinedCalibration {
  CameraIntrinsics intrinsics;
  nlohmann::json report;
};

RefinedCalibration refine_calibration(const Options& opt, const SystemConfig& config, const CameraIntrinsics& given) {
  const SelfCalibrationConfig& sc = config.mapping.self_calibration;
  SystemConfig pass_config = config;
  pass_config.densify.enabled = false;
  RefinedCalibration out{given, {{"given", intrinsics_json(given)}, {"passes", nlohmann::json::array()}}};
  for (int pass = 1; pass <= sc.max_passes; ++pass) {
    const PinholeCamera camera(out.intrinsics);
    SlamSystem slam(pass_config, camera, RunMode::kSequential);
    auto source = open_dataset(opt.dataset, parse_dataset_format(opt.format));
    skip_frames(*source, opt.start_frame);
    const cv::Mat mask = source->fov_mask();
    std::size_t frames = 0, tracked = 0;
    while (auto frame = source->next()) {
      if (opt.max_frames && frames >= opt.max_frames) break;
      if (frames == 0) check_frame_size(opt, frame->image, camera);
      ++frames;
      if (slam.track(frame->image, frame->index, frame->timestamp, mask).T_w_c) ++tracked;
    }
    slam.flush();
    const std::shared_ptr<const Map> map = slam.final_map();
    IntrinsicsEstimate est;
    if (map) {
      est = estimate_intrinsics(*map, camera, sc);
    } else {
      est.message = "tracking never initialised";
    }
    nlohmann::json j{{"pass", pass},
                     {"frames", frames},
                     {"frames_tracked", tracked},
                     {"ok", est.ok},
                     {"keyframes", est.keyframes},
                     {"landmarks", est.landmarks},
                     {"initial_rms_px", est.initial_rms_px},
                     {"final_rms_px", est.final_rms_px}};
    if (!est.message.empty()) j["message"] = est.message;
    j["parameters"] = nlohmann::json::array();
    std::string line;
    for (const auto& p : est.parameters) {
      j["parameters"].push_back(
          {{"name", p.name}, {"given", p.given}, {"estimate", p.estimate}, {"sigma", p.sigma}, {"refined", p.refined}});
      if (!p.refined) j["parameters"].back()["kept"] = p.kept;
      line += fmt::format("; {} {:.5g} -> {:.5g} (sd {:.2g}){}", p.name, p.given, p.estimate, p.sigma,
                          p.refined ? "" : ": kept, " + p.kept);
    }
    if (!opt.quiet)
      log().info("calibration pass {}/{}: {} of {} frames tracked, {} keyframes{}{}", pass, sc.max_passes, tracked,
                 frames, est.keyframes, line, est.ok ? "" : "; " + est.message);
    const CameraIntrinsics before = out.intrinsics;
    if (est.ok) out.intrinsics = est.intrinsics;
    out.report["passes"].push_back(std::move(j));
    const double focal_change = std::abs(out.intrinsics.fx - before.fx) / before.fx;
    const double distortion_change =
        std::max(std::abs(out.intrinsics.dist[0] - before.dist[0]), std::abs(out.intrinsics.dist[1] - before.dist[1]));
    if (!est.ok || (focal_change < sc.min_focal_change && distortion_change < sc.max_distortion_change)) break;
  }
  out.report["refined"] = intrinsics_json(out.intrinsics);
  return out;
}

nlohmann::json dense_report_json(const DenseStageReport& r) {
  nlohmann::json j;
  j["matcher"] = r.matcher;
  j["outlier_filter"] = r.outlier_filter;
  j["denoiser"] = r.denoiser;
  j["pairs_densified"] = r.densify.pairs_done;
  j["pairs_without_points"] = r.densify.pairs_failed;
  j["seeds"] = r.densify.seeds;
  j["propagated"] = r.densify.propagated;
  j["fused_points"] = r.raw_points;
  j["points"] = r.final_points;
  j["interpolated_points"] = r.interpolated_points;
  j["outliers_removed"] = r.postprocess.outliers_removed;
  j["feature_ms_total"] = r.densify.feature_ms;
  j["propagation_ms_total"] = r.densify.propagation_ms;
  j["fusion_ms_total"] = r.densify.fusion_ms;
  j["finish_ms"] = r.finish_ms;
  j["postprocess_ms"] = r.postprocess_ms;
  j["last_keyframe_to_final_cloud_ms"] = r.finish_ms + r.postprocess_ms;
  j["cloud_lag_ms"] = tools::lag_json(r.densify.cloud_lag_ms);
  j["published_lag_ms"] = tools::lag_json(r.densify.published_lag_ms);
  j["updates"] = {{"runs", r.densify.hook_runs}, {"while_pairs_waited", r.densify.hook_runs_forced}};
  // Where that time went: the pairs still to do when the sweep ended, the fusion of the keyframes
  // they touched, the cloud, and the post-processing of the tiles that changed.
  j["finish"] = {{"pairs", r.densify.finish_pairs},
                 {"pairs_ms", r.densify.finish_pairs_ms},
                 {"wait_background_ms", r.densify.finish_wait_ms},
                 {"fusion_keyframes", r.densify.finish_keyframes},
                 {"fusion_ms", r.densify.finish_fusion_ms},
                 {"cloud_ms", r.densify.finish_cloud_ms},
                 {"postprocess_tiles", r.postprocess.tiles_processed},
                 {"postprocess_tiles_total", r.postprocess.tiles}};
  // How the background kept up during the run (pairs redone, speculated; where its time went).
  j["background"] = tools::densify_background_json(r.densify);
  j["quality"] = tools::densify_quality_json(r.densify);
  if (r.quality_error.empty()) {
    j["quality"].update(tools::held_out_json(r.quality));
  } else {
    j["quality"]["error"] = r.quality_error;
  }
  j["quality"]["check_ms"] = r.quality_ms;
  if (!r.densify.last_reason.empty()) j["last_reason"] = r.densify.last_reason;
  if (!r.postprocess_error.empty()) j["postprocess_error"] = r.postprocess_error;
  return j;
}

// The run as an MCAP file (core/io/mcap_recording.hpp): every pose at its frame's time, then,
// stamped with the last frame, the keyframe path, the sparse map, the dense cloud and a status
// with the run's counts and the held-out-view check.
void write_mcap(const std::string& path, const Trajectory& trajectory, const MapSnapshotPtr& map,
                const PointCloud& dense, const nlohmann::json& summary) {
  McapRecording rec(path);
  for (const StampedPose& p : trajectory) rec.pose(p.timestamp, p.T_w_c);
  const double end = trajectory.empty() ? 0.0 : trajectory.back().timestamp;
  ros2::StatusFields st;
  st.stamp = end;
  st.frame = McapRecording::kWorldFrame;
  st.tracking_state = "FINISHED";
  st.tracking_reason = "offline run: " + std::to_string(summary.value("frames_tracked", 0)) + " of " +
                       std::to_string(summary.value("frames", 0)) + " frames tracked";
  st.source_state = "finished";
  st.exploration_finished = true;
  if (map) {
    rec.keyframes(end, keyframe_trajectory(*map));
    rec.sparse_map(end, sparse_cloud(*map));
    st.keyframes = static_cast<std::uint32_t>(map->keyframes.size());
    st.sparse_points = map->landmarks.size();
    st.map_id = map->map_id;
  }
  const auto count = [&](const char* key) { return static_cast<std::uint32_t>(summary.value(key, 0)); };
  st.maps = count("maps");
  st.maps_in_atlas = count("maps_in_atlas");
  st.maps_merged = count("maps_merged");
  st.loops_closed = count("loops_closed");
  if (!dense.empty()) {
    rec.dense_cloud(end, dense);
    st.dense_points = dense.size();
    if (summary.contains("dense") && summary["dense"]["quality"].contains("agreeing_fraction")) {
      const auto& q = summary["dense"]["quality"];
      st.dense_agreement = q["agreeing_fraction"].get<double>();
      st.dense_median_relative = q["median_relative"].get<double>();
      st.dense_coverage = q["coverage"].get<double>();
    }
  }
  rec.status(st);
  rec.close();
}

int run(const Options& opt) {
  SystemConfig config = opt.config.empty() ? SystemConfig{} : load_system_config(opt.config);
  if (opt.localization_only) config.tracking.localization_only = true;
  if (opt.no_dense) config.densify.enabled = false;
  set_log_level(config.log_level);
  if (!opt.mcap.empty()) {
    // Told now rather than after the run: the folder the MCAP file goes to must exist.
    const fs::path parent = fs::absolute(opt.mcap).parent_path();
    if (!fs::is_directory(parent))
      throw IoError(opt.mcap + ": --mcap names a file in '" + parent.string() + "', which is not a folder");
  }
  if (opt.refine_calibration && !opt.load_map.empty())
    throw InputError("--refine-calibration builds its own maps: it does not combine with --load-map");
  const RunMode mode = opt.mode == "threaded" ? RunMode::kThreaded : RunMode::kSequential;

  auto source = open_dataset(opt.dataset, parse_dataset_format(opt.format));
  std::optional<CameraIntrinsics> intrinsics;
  if (!opt.calibration.empty()) intrinsics = read_calibration(opt.calibration);
  if (!intrinsics) intrinsics = source->calibration();
  if (!intrinsics) {
    throw IoError("no calibration for '" + opt.dataset + "': the data set has none, pass --calibration FILE");
  }
  std::shared_ptr<Map> loaded;
  if (!opt.load_map.empty()) {
    LoadedMap lm = load_map(opt.load_map);
    loaded = lm.map;
    if (opt.calibration.empty() && !source->calibration()) intrinsics = lm.camera;
  }
  fs::create_directories(opt.output);
  nlohmann::json calibration_report;
  if (opt.refine_calibration) {
    RefinedCalibration refined = refine_calibration(opt, config, *intrinsics);
    intrinsics = refined.intrinsics;
    calibration_report = std::move(refined.report);
    write_opencv_calibration((fs::path(opt.output) / "calibration_refined.yaml").string(), *intrinsics);
    write_ros_camera_info((fs::path(opt.output) / "camera_info_refined.yaml").string(), *intrinsics);
    calibration_report["files"] = {"calibration_refined.yaml", "camera_info_refined.yaml"};
  }
  const PinholeCamera camera(*intrinsics);
  log().info("qdslam-run: {} ({} frames), {}x{}, {} mode", source->description(), source->size(), camera.width(),
             camera.height(), opt.mode);

  // Plugins are created before the first frame: an unknown or broken one stops the run here.
  DenseStage dense({config.densify, config.postprocess}, camera);
  SlamSystem slam(config, camera, mode);
  // Unpaced, the recording is read as fast as the stages go: tracking may wait for mapping.
  slam.set_replay(!opt.realtime);
  if (loaded) slam.load_map(loaded);
  if (dense.enabled()) {
    slam.on_mapping_output([&dense](const MappingOutput& o) {
      if (o.snapshot) dense.add_snapshot(o.snapshot);
    });
  }
  const cv::Mat mask = source->fov_mask();

  RefinedTrajectory poses;
  Trajectory groundtruth;
  std::map<std::string, int> state_frames;
  nlohmann::json transitions = nlohmann::json::array();
  std::size_t frames = 0, tracked = 0, skipped = 0;
  std::optional<std::size_t> first_tracked;
  std::vector<bool> posed;                // by frame index from --start-frame: has a live pose
  std::vector<std::size_t> live_frames;   // frame index of each live pose, in order
  const bool tty = isatty(STDERR_FILENO) && !opt.quiet;
  skip_frames(*source, opt.start_frame);
  const auto start = std::chrono::steady_clock::now();
  while (auto frame = source->next()) {
    if (opt.max_frames && frames >= opt.max_frames) break;
    if (opt.realtime) {
      // A recording without a rate (frames numbered, not timed) plays at --fps.
      const double fps = source->fps() > 0 ? source->fps() : opt.fps;
      std::this_thread::sleep_until(start + std::chrono::duration<double>(static_cast<double>(frames) / fps));
    }
    if (frames == 0) check_frame_size(opt, frame->image, camera);
    if (frame->T_w_c_gt) groundtruth.push_back({frame->timestamp, *frame->T_w_c_gt});
    const TrackingOutput out = slam.track(frame->image, frame->index, frame->timestamp, mask);
    ++frames;
    ++state_frames[to_string(out.state)];
    if (out.skipped) ++skipped;
    if (out.state_changed || out.skipped) {
      transitions.push_back({{"frame", out.frame_index}, {"state", to_string(out.state)}, {"reason", out.reason}});
      log().info("frame {}: {} — {}", out.frame_index, to_string(out.state), out.reason);
    }
    poses.add(out);
    const std::size_t run_index = frame->index - opt.start_frame;
    if (posed.size() <= run_index) posed.resize(run_index + 1, false);
    if (out.T_w_c) {
      posed[run_index] = true;
      live_frames.push_back(frame->index);
      ++tracked;
      if (!first_tracked) first_tracked = out.frame_index;
    }
    if (tty) {
      std::cerr << "\rframe " << frames << "/" << source->size() << "  " << to_string(out.state) << "  tracked "
                << out.tracked << "        " << std::flush;
    } else if (!opt.quiet && frames % 100 == 0) {
      log().info("{} frames, {} tracked", frames, tracked);
    }
  }
  if (tty) std::cerr << "\n";
  slam.flush();
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  const fs::path out_dir(opt.output);
  // trajectory.tum: every frame re-anchored on its reference keyframe's final pose (as ORB-SLAM and
  // stella_vslam write theirs); trajectory_live.tum: the poses as tracking published them.
  // Only the frames of the final map (the largest: the active one, or one the atlas never merged;
  // and the maps merged into it): another map has its own world; its frames count as
  // frames_tracked_other_maps and are back-filled.
  const MapSnapshotPtr final_map = slam.final_snapshot();
  const Trajectory trajectory = poses.compose(final_map), live = poses.live(final_map);
  const std::size_t tracked_all_maps = tracked;
  live_frames = poses.frame_indices(final_map);
  tracked = live_frames.size();
  std::fill(posed.begin(), posed.end(), false);
  for (std::size_t index : live_frames) posed[index - opt.start_frame] = true;
  write_tum((out_dir / "trajectory.tum").string(), trajectory);
  write_tum((out_dir / "trajectory_live.tum").string(), live);
  nlohmann::json summary;
  summary["dataset"] = opt.dataset;
  summary["source"] = source->description();
  summary["mode"] = opt.mode;
  summary["start_frame"] = opt.start_frame;
  summary["frames"] = frames;
  summary["frames_skipped"] = skipped;
  summary["frames_tracked"] = tracked;
  summary["frames_tracked_other_maps"] = tracked_all_maps - tracked;
  summary["tracked_fraction"] = frames ? static_cast<double>(tracked) / static_cast<double>(frames) : 0.0;
  summary["first_tracked_frame"] = first_tracked ? nlohmann::json(*first_tracked) : nlohmann::json(nullptr);
  summary["frames_per_state"] = state_frames;
  summary["transitions"] = transitions;
  summary["wall_time_s"] = wall_s;
  summary["calibration"] = intrinsics_json(*intrinsics);
  if (!calibration_report.is_null()) summary["self_calibration"] = calibration_report;
  const StageTimings t = slam.timings();
  summary["timing"] = {{"tracking", timing_summary(t.tracking_ms)},
                       {"local_mapping", timing_summary(t.mapping_ms)},
                       {"loop_closing", timing_summary(t.loop_ms)}};
  {
    // The stages' shares of the process's CPU over the sweep (before the dense finish): tracking's
    // calls (their parallel work on TBB's workers included), local mapping's thread, the densifier's background
    // threads; `other` is the rest (reading and decoding frames, OpenCV's and TBB's workers, the main thread's
    // bookkeeping).
    const double process = process_cpu_ms();
    const double densify = dense.enabled() ? dense.stats().background_cpu_ms : 0.0;
    const double other = std::max(0.0, process - t.tracking_cpu_ms - t.mapping_thread_cpu_ms - densify);
    const auto share = [&](double ms) { return process > 0 ? ms / process : 0.0; };
    summary["cpu"] = {{"sweep_s", process / 1e3},
                      {"tracking_s", t.tracking_cpu_ms / 1e3},
                      {"local_mapping_s", t.mapping_thread_cpu_ms / 1e3},
                      {"densify_background_s", densify / 1e3},
                      {"other_s", other / 1e3},
                      {"shares",
                       {{"tracking", share(t.tracking_cpu_ms)},
                        {"local_mapping", share(t.mapping_thread_cpu_ms)},
                        {"densify_background", share(densify)},
                        {"other", share(other)}}}};
  }
  summary["keyframes_requested"] = slam.keyframes_requested();
  {
    // How local mapping's cost grows with the map, one line per keyframe request.
    std::ofstream csv((out_dir / "mapping.csv").string());
    csv << "request,map_keyframes,map_landmarks,mapping_cpu_ms,insert_cpu_ms,triangulate_cpu_ms,fuse_cpu_ms,"
           "ba_cpu_ms,cull_cpu_ms,snapshot_cpu_ms,masks_cpu_ms,snapshot_changes,loop_cpu_ms,mapping_wall_ms\n";
    for (std::size_t i = 0; i < t.map_keyframes.size(); ++i) {
      const MappingProfile& p = t.mapping_cpu[i];
      csv << i << ',' << t.map_keyframes[i] << ',' << t.map_landmarks[i] << ',' << p.total_ms << ',' << p.insert_ms
          << ',' << p.triangulate_ms << ',' << p.fuse_ms << ',' << p.ba_ms << ',' << p.cull_ms << ',' << p.snapshot_ms
          << ',' << p.masks_ms << ',' << t.snapshot_changes[i] << ',' << t.loop_ms[i] << ',' << t.mapping_ms[i] << '\n';
    }
  }
  const std::vector<MergeReport> merges = slam.merges();
  summary["maps"] = slam.maps_started();
  summary["maps_merged"] = merges.size();
  summary["maps_in_atlas"] = slam.atlas_maps();  // inactive maps left at the end (not merged)
  if (final_map) summary["final_map_id"] = final_map->map_id;  // the map of the outputs
  summary["merges"] = nlohmann::json::array();
  for (const MergeReport& m : merges)
    summary["merges"].push_back({{"map", m.merged_map},
                                 {"into_map", m.active_map},
                                 {"keyframe", m.keyframe},
                                 {"frame", m.frame_index},
                                 {"match_frame", m.match_frame_index},
                                 {"matches", m.place_matches},
                                 {"sim3_inliers", m.sim3_inliers},
                                 {"scale", m.scale},
                                 {"keyframes_added", m.keyframes_added},
                                 {"landmarks_added", m.landmarks_added},
                                 {"fused", m.fused},
                                 {"global_ba_ok", m.global_ba.ok},
                                 {"global_ba_background", m.ba_deferred},
                                 {"detect_ms", m.detect_ms},
                                 {"merge_ms", m.merge_ms},
                                 {"ba_ms", m.ba_ms}});
  const std::vector<LoopReport> loops = slam.loops();
  summary["loop_closing"] = slam.loop_closing();
  summary["loops_closed"] = loops.size();
  summary["loops"] = nlohmann::json::array();
  for (const LoopReport& l : loops)
    summary["loops"].push_back({{"keyframe", l.keyframe},
                                {"loop_keyframe", l.loop_keyframe},
                                {"frame", l.frame_index},
                                {"loop_frame", l.loop_frame_index},
                                {"matches", l.loop_matches},
                                {"sim3_inliers", l.sim3_inliers},
                                {"scale", l.scale},
                                {"correction", l.correction_m},
                                {"fused", l.fused},
                                {"corrected_keyframes", l.corrected_keyframes},
                                {"graph_edges", l.graph.edges},
                                {"global_ba_ok", l.ba.ok},
                                {"global_ba_background", l.ba_deferred},
                                {"detect_ms", l.detect_ms},
                                {"correct_ms", l.correct_ms},
                                {"global_ba_ms", l.ba_ms}});
  {
    // The global BAs that ran in the background (threaded runs): started, applied, aborted by a
    // newer loop or merge or a reset, failed; their thread's CPU.
    const GlobalBaStats g = slam.global_ba_stats();
    summary["global_ba_background"] = {{"started", g.started},
                                       {"applied", g.applied},
                                       {"aborted", g.aborted},
                                       {"failed", g.failed},
                                       {"cpu_ms", g.cpu_ms}};
  }
  PointCloud dense_cloud;
  if (const MapSnapshotPtr& map = final_map) {
    write_tum((out_dir / "keyframes.tum").string(), keyframe_trajectory(*map));
    write_sparse_ply((out_dir / "sparse.ply").string(), *map);
    summary["keyframes"] = map->keyframes.size();
    summary["landmarks"] = map->landmarks.size();
    if (auto owned = slam.final_map()) save_map((out_dir / "map.qdmap").string(), *owned, *intrinsics);
    if (dense.enabled()) {
      if (!opt.quiet) log().info("densifying the remaining keyframe pairs and post-processing ...");
      DenseStageReport report;
      dense_cloud = dense.finish(map, &report);
      write_ply((out_dir / "dense.ply").string(), dense_cloud);
      if (!opt.quiet) log().info("checking the cloud against held-out keyframes ...");
      dense.check_quality(dense_cloud, report);
      summary["dense"] = dense_report_json(report);
    }
    if (groundtruth.size() >= 3 && map->keyframes.size() >= 3) {
      try {
        summary["keyframe_ate"] = evaluate_trajectory(keyframe_trajectory(*map), groundtruth);
      } catch (const Error& e) {
        summary["keyframe_ate_error"] = e.what();
      }
    }
  } else {
    write_tum((out_dir / "keyframes.tum").string(), {});
    summary["keyframes"] = 0;
    summary["landmarks"] = 0;
  }
  if (!groundtruth.empty()) {
    write_tum((out_dir / "groundtruth.tum").string(), groundtruth);
    if (trajectory.size() >= 3) {
      try {
        summary["ate"] = evaluate_trajectory(trajectory, groundtruth);
        summary["ate_live"] = evaluate_trajectory(live, groundtruth);
      } catch (const Error& e) {
        summary["ate_error"] = e.what();
      }
    }
  }
  // trajectory_full.tum: the live poses and the back-filled ones; trajectory_full_sources.txt says
  // which is which.
  Backfilled filled;
  if (const MapSnapshotPtr& map = final_map; map && !opt.no_backfill && !map->keyframes.empty())
    filled = backfill(opt, config, camera, map, posed);
  {
    std::vector<std::tuple<double, std::size_t, bool, SE3d>> all;
    for (std::size_t i = 0; i < trajectory.size(); ++i)
      all.emplace_back(trajectory[i].timestamp, live_frames[i], true, trajectory[i].T_w_c);
    for (std::size_t i = 0; i < filled.poses.size(); ++i)
      all.emplace_back(filled.poses[i].timestamp, filled.frames[i], false, filled.poses[i].T_w_c);
    std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return std::get<0>(a) < std::get<0>(b); });
    Trajectory full;
    std::ofstream sources((out_dir / "trajectory_full_sources.txt").string());
    sources << "# the poses of trajectory_full.tum, line by line: timestamp frame_index live|backfilled\n";
    for (const auto& [ts, index, live_pose, T] : all) {
      full.push_back({ts, T});
      sources << fmt::format("{:.6f} {} {}\n", ts, index, live_pose ? "live" : "backfilled");
    }
    write_tum((out_dir / "trajectory_full.tum").string(), full);
    summary["frames_backfilled"] = filled.poses.size();
    summary["frames_backfill_attempted"] = filled.attempted;
    summary["frames_posed"] = full.size();
    if (!groundtruth.empty() && full.size() >= 3) {
      try {
        summary["ate_full"] = evaluate_trajectory(full, groundtruth);
      } catch (const Error& e) {
        summary["ate_full_error"] = e.what();
      }
    }
  }
  summary["cpu"]["run_s"] = process_cpu_ms() / 1e3;  // the whole run, the dense finish and the evaluation included
  std::ofstream((out_dir / "summary.json").string()) << summary.dump(2) << "\n";
  if (!opt.mcap.empty()) {
    write_mcap(opt.mcap, trajectory, final_map, dense_cloud, summary);
    if (!opt.quiet) log().info("wrote {}", opt.mcap);
  }

  std::cout << "frames " << frames << ", tracked " << tracked << " ("
            << (frames ? 100.0 * static_cast<double>(tracked) / static_cast<double>(frames) : 0.0) << "%), keyframes "
            << summary["keyframes"] << ", landmarks " << summary["landmarks"] << "\n";
  if (slam.maps_started() > 1) {
    std::cout << "maps " << slam.maps_started() << ", merged " << merges.size() << ":";
    for (const MergeReport& m : merges) std::cout << " frame " << m.frame_index << " -> " << m.match_frame_index;
    std::cout << "; " << tracked_all_maps - tracked << " live poses in maps left unmerged\n";
  }
  if (!loops.empty()) {
    std::cout << "loops closed " << loops.size() << ":";
    for (const LoopReport& l : loops) std::cout << " frame " << l.frame_index << " -> " << l.loop_frame_index;
    std::cout << "\n";
  }
  if (!opt.no_backfill) {
    std::cout << "back-filled " << filled.poses.size() << " of the " << filled.attempted
              << " frames without a live pose (trajectory_full.tum: " << summary["frames_posed"] << " of " << frames
              << " frames posed)\n";
  }
  if (summary.contains("ate")) {
    std::cout << "ATE RMSE (Sim3) " << summary["ate"]["ate"]["rmse"] << " = " << summary["ate"]["ate_rmse_percent_of_path"]
              << "% of the path (as tracked live: " << summary["ate_live"]["ate_rmse_percent_of_path"] << "%)\n";
  }
  std::cout << "tracking p50 " << summary["timing"]["tracking"].value("p50_ms", 0.0) << " ms, p99 "
            << summary["timing"]["tracking"].value("p99_ms", 0.0) << " ms\n";
  if (summary.contains("dense")) {
    std::cout << "dense cloud " << summary["dense"]["points"] << " points (" << summary["dense"]["interpolated_points"]
              << " interpolated) from " << summary["dense"]["pairs_densified"]
              << " keyframe pairs, ready " << summary["dense"]["last_keyframe_to_final_cloud_ms"]
              << " ms after the last keyframe\n";
  }
  std::cout << "results in " << out_dir.string()
            << " (trajectory.tum, trajectory_live.tum, trajectory_full.tum, keyframes.tum, sparse.ply, "
            << "map.qdmap, " << (summary.contains("dense") ? "dense.ply, " : "") << "mapping.csv, summary.json)\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  qdslam::keep_freed_memory_for_reuse();  // per-frame buffers are reused, not faulted in again
  CLI::App app{"Run qdslam's tracking and local mapping over a recorded data set"};
  Options opt;
  app.add_option("--dataset", opt.dataset, "data set: folder (synth, TUM-style, KITTI) or video file")->required();
  app.add_option("--format", opt.format, "data set layout")
      ->check(CLI::IsMember({"auto", "synth", "tum", "kitti", "video"}));
  app.add_option("--config", opt.config, "YAML config (defaults: config/default.yaml)");
  app.add_option("--calibration", opt.calibration, "camera calibration (OpenCV / ROS camera_info / ORB-SLAM YAML)");
  app.add_flag("--refine-calibration", opt.refine_calibration,
               "estimate the focal length and radial distortion from the recording first (sparse SLAM passes, "
               "mapping.self_calibration), run with the estimate, and write it as calibration_refined.yaml and "
               "camera_info_refined.yaml");
  app.add_option("--output", opt.output, "output folder")->required();
  app.add_option("--mode", opt.mode,
                 "sequential: deterministic, one thread; threaded: mapping on its own thread (without --realtime "
                 "a replay: a frame after a mapping request waits until mapping has processed it, which gives "
                 "the sequential trajectory)")
      ->check(CLI::IsMember({"sequential", "threaded"}));
  app.add_flag("--realtime", opt.realtime,
               "pace frames at the recorded frame rate; threaded tracking then never waits for mapping, as with a "
               "camera");
  app.add_option("--fps", opt.fps,
                 "with --realtime: the rate of a recording that has none (frames numbered, not timed)")
      ->check(CLI::Range(0.1, 1000.0))
      ->capture_default_str();
  app.add_option("--start-frame", opt.start_frame, "skip the data set's first N frames");
  app.add_option("--max-frames", opt.max_frames, "stop after N frames (0 = all)");
  app.add_option("--load-map", opt.load_map, "start from a saved map (relocalises in it)");
  app.add_flag("--localization-only", opt.localization_only, "track without adding keyframes (with --load-map)");
  app.add_flag("--no-dense", opt.no_dense, "skip densification (same as densify.enabled: false)");
  app.add_flag("--no-backfill", opt.no_backfill,
               "do not localise the frames without a live pose against the final map afterwards (trajectory_full.tum "
               "then holds the live poses only)");
  app.add_flag("--quiet", opt.quiet, "no progress output");
  app.add_option("--mcap", opt.mcap,
                 "also write the run as an MCAP file of ROS 2 messages (poses, /tf, keyframe path, sparse and dense "
                 "clouds, status) for ros2 bag, Foxglove, Lichtblick");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(opt);
  } catch (const Error& e) {
    std::cerr << "qdslam-run: " << e.what() << "\n";
    return 1;
  } catch (const cv::Exception& e) {
    std::cerr << "qdslam-run: OpenCV error: " << e.what() << "\n";
    return 1;
  }
}
