// qdslam-bench-dense: the densifier benchmark. Takes a synthetic sequence (generated here with
// the synth library, or an existing `qdslam-synth --depth` folder), builds a sparse map from the
// ground-truth poses (ORB keyframes, landmarks triangulated between neighbouring keyframes), feeds
// it to the Densifier keyframe by keyframe as SLAM would (incremental mode) or all at once (batch
// mode) through DenseStage (densification, fusion and the configured post-processing, as
// qdslam-run and the server do), and reports per-pair times, propagation throughput, point
// count, fusion time, the time from the last keyframe to the final post-processed cloud (with
// what finish() spent it on), and the accuracy of both the fused and the final cloud against
// surface.ply: RMSE of the point-to-surface distance (absolute and as % of the median scene
// depth) and the coverage of the surface seen by >= 2 keyframes.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/base/stage_clock.hpp"
#include "core/dense/densifier.hpp"
#include "core/dense/neighbourhood_graph.hpp"
#include "core/dense/plugin_registry.hpp"
#include "core/eval/cloud_eval.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/ply.hpp"
#include "core/mapping/landmark_creation.hpp"
#include "core/pipeline/dense_stage.hpp"
#include "core/pipeline/system_config.hpp"
#include "core/tracking/frame_builder.hpp"
#include "tools/common/densify_json.hpp"
#include "tools/common/progress.hpp"
#include "tools/synth/sequence.hpp"

namespace fs = std::filesystem;
using namespace qdslam;

namespace {

using Clock = std::chrono::steady_clock;

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

struct Options {
  std::string dataset;
  std::string generate;
  int width = 640, height = 480, frames = 300;
  std::uint64_t seed = 1;
  int keyframe_stride = 5;
  int triangulation_neighbours = 2;
  std::string config;
  std::string matcher;
  std::string mode = "incremental";
  bool realtime = false;
  double slowdown = 1.0;
  double coverage_distance = 0.0;
  std::string output_cloud;
  std::string output_fused;
  std::string json;
  bool no_postprocess = false;
  bool compare_whole = false;
};

nlohmann::json postprocess_json(const PostprocessStats& p) {
  return {{"outlier_filter", p.outlier_filter},
          {"denoiser", p.denoiser},
          {"input_points", p.input_points},
          {"outliers_removed", p.outliers_removed},
          {"output_points", p.output_points},
          {"graph_ms", p.graph_ms},
          {"outlier_ms", p.outlier_ms},
          {"restrict_ms", p.restrict_ms},
          {"denoise_ms", p.denoise_ms},
          {"total_ms", p.total_ms},
          {"tiles", p.tiles},
          {"tiles_processed", p.tiles_processed},
          {"tile_points", p.tile_points},
          {"tiling_ms", p.tiling_ms},
          {"assemble_ms", p.assemble_ms}};
}

struct KeyframeInput {
  FrameDataPtr frame;
  SE3d T_w_c;
  cv::Mat depth;  // GT depth (mm, CV_32F), empty when the sequence has none
  double timestamp = 0.0;
};

// Ground-truth visibility per mesh vertex counted over keyframes (in the image, facing the camera,
// not occluded according to the keyframe's GT depth map).
std::vector<float> keyframe_views(const TriangleMesh& mesh, const std::vector<KeyframeInput>& kfs,
                                  const PinholeCamera& cam) {
  std::vector<float> views(mesh.vertices.size(), 0.0f);
  for (const KeyframeInput& k : kfs) {
    const SE3d T_c_w = k.T_w_c.inverse();
    const Eigen::Vector3d c = k.T_w_c.translation();
    for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
      const Eigen::Vector3d& p = mesh.vertices[v];
      if (!mesh.normals.empty() && mesh.normals[v].cast<double>().dot(c - p) <= 0.0) continue;
      const Eigen::Vector3d pc = T_c_w * p;
      const auto px = cam.project(pc);
      if (!px || !cam.in_image(*px)) continue;
      const int x = static_cast<int>(std::lround(px->x())), y = static_cast<int>(std::lround(px->y()));
      const float z = k.depth.at<float>(y, x);
      if (z <= 0.0f || std::abs(z - pc.z()) > 0.01 * pc.z() + 0.3) continue;
      views[v] += 1.0f;
    }
  }
  return views;
}

double median_of(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

nlohmann::json stats_json(const DensifyStats& s, double wall_ms) {
  const double pairs = std::max<double>(1.0, static_cast<double>(s.pairs_done));
  return {{"pairs_done", s.pairs_done},
          {"pairs_failed", s.pairs_failed},
          {"seeds", s.seeds},
          {"propagated", s.propagated},
          {"points", s.points},
          {"feature_ms_total", s.feature_ms},
          {"propagation_ms_total", s.propagation_ms},
          {"fusion_ms_total", s.fusion_ms},
          {"fusion_updates", s.fusion_updates},
          {"fusion_keyframes", s.fusion_keyframes},
          {"feature_ms_per_pair", s.feature_ms / pairs},
          {"propagation_ms_per_pair", s.propagation_ms / pairs},
          {"propagated_per_second_per_thread", s.propagation_ms > 0 ? s.propagated / (s.propagation_ms / 1000.0) : 0.0},
          {"wall_ms", wall_ms},
          {"background", tools::densify_background_json(s)},
          {"quality", tools::densify_quality_json(s)},
          {"cloud_lag_ms", tools::lag_json(s.cloud_lag_ms)},
          {"published_lag_ms", tools::lag_json(s.published_lag_ms)},
          {"last_reason", s.last_reason}};
}

int run(const Options& o) {
  std::string dir = o.dataset;
  if (!o.generate.empty()) {
    synth::SynthConfig sc;
    sc.output = o.generate;
    sc.width = o.width;
    sc.height = o.height;
    sc.frames = o.frames;
    sc.seed = o.seed;
    sc.depth = true;
    sc.command_line = "qdslam-bench-dense";
    std::cerr << "qdslam-bench-dense: generating " << o.generate << "\n";
    synth::generate_sequence(sc, &std::cerr);
    dir = o.generate;
  }
  SystemConfig config = o.config.empty() ? SystemConfig{} : load_system_config(o.config);
  set_log_level(config.log_level);
  if (!o.matcher.empty()) config.densify.matcher = o.matcher;
  config.densify.enabled = true;
  if (o.no_postprocess) {
    config.postprocess.outlier_filter = "none";
    config.postprocess.denoiser = "none";
    config.postprocess.tile_voxels = 0.0;
  }
  const DensifyConfig& dcfg = config.densify;

  auto source = open_dataset(dir, DatasetFormat::kSynth);
  const auto calib = source->calibration();
  if (!calib) throw IoError(dir + ": the sequence has no calibration");
  const PinholeCamera camera(*calib);
  const FrameBuilder builder(config.preprocess, config.features, camera);
  // Plugins are created here: an unknown one stops the run before the images are read.
  DenseStage stage({config.densify, config.postprocess}, camera);

  // Keyframes every `keyframe_stride` frames with their GT poses.
  std::vector<KeyframeInput> kfs;
  tools::Progress reading(10);
  std::size_t index = 0;
  while (auto f = source->next()) {
    if (index++ % static_cast<std::size_t>(o.keyframe_stride) != 0) continue;
    if (!f->T_w_c_gt) throw IoError(dir + ": frame " + f->name + " has no ground-truth pose");
    KeyframeInput k;
    k.frame = builder.build(f->image, f->index, f->timestamp, source->fov_mask());
    k.T_w_c = *f->T_w_c_gt;
    k.timestamp = f->timestamp;
    const fs::path dpath = fs::path(dir) / "depth" / fs::path(f->name).filename();
    if (fs::exists(dpath)) {
      const cv::Mat d16 = cv::imread(dpath.string(), cv::IMREAD_UNCHANGED);
      if (d16.type() != CV_16UC1 || d16.size() != f->image.size()) throw IoError(dpath.string() + ": not a 16-bit depth PNG of the frame's size");
      d16.convertTo(k.depth, CV_32F, 0.01);
    }
    kfs.push_back(std::move(k));
    reading.update(kfs.size(), "qdslam-bench-dense: keyframe " + std::to_string(kfs.size()) + " (frame " +
                                   std::to_string(index - 1) + ")");
  }
  reading.done();
  if (kfs.size() < 2) throw InputError("fewer than two keyframes: lower --keyframe-stride");

  // Sparse map from the GT poses, built keyframe by keyframe as local mapping would.
  Map map;
  const bool inc = o.mode == "incremental";
  const auto t_start = Clock::now();
  std::vector<KeyframeId> ids;
  tools::Progress feeding(1, inc);
  for (std::size_t i = 0; i < kfs.size(); ++i) {
    if (inc && o.realtime)
      std::this_thread::sleep_until(t_start +
                                    std::chrono::duration<double>(o.slowdown * (kfs[i].timestamp - kfs[0].timestamp)));
    const KeyframeId id = map.add_keyframe(kfs[i].frame, kfs[i].T_w_c);
    for (int n = 1; n <= o.triangulation_neighbours && static_cast<int>(ids.size()) - n >= 0; ++n)
      triangulate_pair(map, ids[ids.size() - static_cast<std::size_t>(n)], id, camera, config.mapping);
    map.update_covisibility(id);
    ids.push_back(id);
    if (inc) stage.add_snapshot(map.snapshot());
    if ((i + 1) % 10 == 0)
      feeding.update(i + 1, "qdslam-bench-dense: fed " + std::to_string(i + 1) + "/" + std::to_string(kfs.size()) +
                                " keyframes, " + std::to_string(stage.stats().pairs_done) + " pairs done");
  }
  feeding.done();
  const auto t_last = Clock::now();
  const double cpu_last = process_cpu_ms();
  // Batch: the whole map at once (nothing settled yet, so finish() densifies every pair).
  PointCloud fused;
  DenseStageReport report;
  std::cerr << "qdslam-bench-dense: finishing (" << (inc ? "remaining pairs" : "every pair")
            << ", fusion, post-processing)\n";
  const PointCloud cloud = stage.finish(inc ? nullptr : map.snapshot(), &report, &fused);
  const double finish_ms = ms_between(t_last, Clock::now());
  const double finish_cpu_ms = process_cpu_ms() - cpu_last;
  const DensifyStats& stats = report.densify;
  const double total_ms = ms_between(t_start, Clock::now());
  std::cerr << "qdslam-bench-dense: " << fused.size() << " fused points from " << stats.pairs_done << " pairs, "
            << cloud.size() << " after post-processing (" << report.interpolated_points
            << " interpolated), final cloud " << finish_ms << " ms after the last keyframe\n";
  if (!report.postprocess_error.empty())
    std::cerr << "qdslam-bench-dense: post-processing failed: " << report.postprocess_error << "\n";

  // Accuracy against the GT surface.
  std::vector<double> depths;
  for (const auto& k : kfs) {
    std::vector<double> z;
    for (int y = 0; y < k.depth.rows; y += 4)
      for (int x = 0; x < k.depth.cols; x += 4)
        if (k.depth.at<float>(y, x) > 0.0f) z.push_back(k.depth.at<float>(y, x));
    if (!z.empty()) depths.push_back(median_of(z));
  }
  if (depths.empty()) {
    const auto snap = map.snapshot();
    for (KeyframeId id : snap->keyframe_order)
      if (auto d = keyframe_median_depth(*snap, *snap->keyframe(id))) depths.push_back(*d);
  }
  const double median_depth = median_of(depths);
  nlohmann::json j;
  j["dataset"] = dir;
  j["mode"] = o.mode;
  j["matcher"] = dcfg.matcher;
  j["keyframes"] = kfs.size();
  j["keyframe_stride"] = o.keyframe_stride;
  j["realtime"] = inc && o.realtime;
  if (inc && o.realtime) j["slowdown"] = o.slowdown;
  j["landmarks"] = map.landmark_count();
  j["image"] = {camera.width(), camera.height()};
  j["median_scene_depth_mm"] = median_depth;
  j["densify"] = stats_json(stats, total_ms);
  j["finish_ms"] = finish_ms;
  j["finish_cpu_ms"] = finish_cpu_ms;
  j["cpu_ms_total"] = process_cpu_ms();
  j["finish"] = {{"densify_finish_ms", report.finish_ms},      {"pairs", stats.finish_pairs},
                 {"pairs_ms", stats.finish_pairs_ms},          {"wait_background_ms", stats.finish_wait_ms},
                 {"fusion_keyframes", stats.finish_keyframes}, {"fusion_ms", stats.finish_fusion_ms},
                 {"cloud_ms", stats.finish_cloud_ms},          {"postprocess_ms", report.postprocess_ms},
                 {"postprocess_tiled", report.tiled},          {"postprocess", postprocess_json(report.postprocess)}};
  if (!report.postprocess_error.empty()) j["postprocess_error"] = report.postprocess_error;
  j["background_threads"] = dcfg.threads;
  j["voxel_footprints"] = dcfg.voxel_footprints;
  j["points"] = fused.size();
  j["final_points"] = cloud.size();
  j["interpolated_points"] = report.interpolated_points;

  // The whole-cloud post-processing of the same fused cloud, for comparison with the tiled one.
  PointCloud whole;
  if (o.compare_whole && !o.no_postprocess) {
    const PostProcessor post(config.postprocess, PluginRegistry::instance());
    PostprocessStats ps;
    whole = post.process(fused, &ps);
    j["whole_cloud_postprocess"] = postprocess_json(ps);
  }
  const fs::path surface = fs::path(dir) / "surface.ply";
  if (!fused.empty() && fs::exists(surface)) {
    TriangleMesh mesh = read_ply_mesh(surface.string());
    const bool have_depth = std::all_of(kfs.begin(), kfs.end(), [](const KeyframeInput& k) { return !k.depth.empty(); });
    if (have_depth) {
      std::cerr << "qdslam-bench-dense: counting keyframe visibility of " << mesh.vertices.size() << " vertices\n";
      std::vector<float> kv = keyframe_views(mesh, kfs, camera);
      bool replaced = false;
      for (auto& s : mesh.scalars)
        if (s.name == "views") {
          s.values = kv;
          replaced = true;
        }
      if (!replaced) mesh.scalars.push_back({"views", kv});
    }
    CloudEvalOptions eo;
    eo.alignment = CloudAlignment::kNone;  // GT poses: the cloud is already in the surface's frame
    eo.min_views = 2;
    eo.coverage_distance = o.coverage_distance > 0 ? o.coverage_distance : 0.01 * median_depth;
    auto accuracy = [&](const PointCloud& c, const char* what) {
      nlohmann::json acc;
      if (c.empty()) return acc;
      std::cerr << "qdslam-bench-dense: evaluating the " << what << " cloud\n";
      const CloudEvalResult r = evaluate_cloud(c, mesh, eo);
      acc = {{"rmse_mm", r.distance.rmse},
             {"rmse_percent_of_median_depth", 100.0 * r.distance.rmse / median_depth},
             {"mean_mm", r.distance.mean},
             {"median_mm", r.distance.median},
             {"p85_mm", r.p85},
             {"max_mm", r.distance.max},
             {"coverage", r.coverage.fraction},
             {"coverage_distance_mm", r.coverage.distance},
             {"coverage_views", have_depth ? "keyframes (GT depth occlusion test)" : "frames (surface.ply views)"},
             {"coverage_min_views", eo.min_views}};
      // Coverage also at qdslam-eval's default distance (1 % of the mesh box diagonal).
      {
        std::vector<Eigen::Vector3d> pts;
        pts.reserve(r.aligned_points.size());
        for (const auto& p : r.aligned_points) pts.push_back(p);
        CoverageOptions co;
        co.distance = r.threshold;
        co.min_views = eo.min_views;
        const CoverageResult cov = surface_coverage(mesh, pts, co);
        acc["coverage_at_eval_threshold"] = cov.fraction;
        acc["eval_threshold_mm"] = r.threshold;
      }
      // Error by the cloud's per-point support: how much the multi-view checks buy.
      for (const char* field : {"views", "support"}) {
        const ScalarField* f = c.scalar(field);
        if (!f) continue;
        std::map<int, std::pair<std::size_t, double>> by;
        for (std::size_t k = 0; k < r.distances.size(); ++k) {
          auto& b = by[std::min(10, static_cast<int>(f->values[r.source_index[k]]))];
          ++b.first;
          b.second += r.distances[k] * r.distances[k];
        }
        nlohmann::json t = nlohmann::json::array();
        for (const auto& [v, b] : by)
          t.push_back(
              {{field, v}, {"points", b.first}, {"rmse_mm", std::sqrt(b.second / static_cast<double>(b.first))}});
        acc["by_" + std::string(field)] = t;
      }
      return acc;
    };
    j["accuracy"] = accuracy(fused, "fused");
    if (!o.no_postprocess) j["accuracy_final"] = accuracy(cloud, "final (post-processed)");
    if (!whole.empty()) j["accuracy_whole_cloud_postprocess"] = accuracy(whole, "whole-cloud post-processed");
  }
  const std::string text = j.dump(2);
  std::cout << text << "\n";
  if (!o.json.empty()) {
    std::ofstream f(o.json);
    if (!(f << text << "\n")) throw IoError(o.json + ": cannot write");
  }
  if (!o.output_cloud.empty()) write_ply(o.output_cloud, cloud);
  if (!o.output_fused.empty()) write_ply(o.output_fused, fused);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  qdslam::keep_freed_memory_for_reuse();  // per-pair buffers are reused, not faulted in again
  Options o;
  CLI::App app{"qdslam-bench-dense: densify a synthetic sequence with ground-truth poses; report timings and accuracy"};
  auto* data = app.add_option("--dataset", o.dataset, "existing qdslam-synth folder (with --depth for the keyframe coverage)");
  auto* gen = app.add_option("--generate", o.generate, "generate a sequence into this folder first (with depth)");
  data->excludes(gen);
  app.add_option("--width", o.width, "generated image width")->capture_default_str();
  app.add_option("--height", o.height, "generated image height")->capture_default_str();
  app.add_option("--frames", o.frames, "generated frames")->capture_default_str();
  app.add_option("--seed", o.seed, "generated scene seed")->capture_default_str();
  app.add_option("--keyframe-stride", o.keyframe_stride, "one keyframe every N frames")->check(CLI::Range(1, 1000))->capture_default_str();
  app.add_option("--triangulation-neighbours", o.triangulation_neighbours,
                 "previous keyframes each new one triangulates landmarks with")
      ->check(CLI::Range(1, 20))
      ->capture_default_str();
  app.add_option("--config", o.config, "system config YAML (densify, preprocess, features, mapping sections)");
  app.add_option("--matcher", o.matcher, "matcher plugin (default: the config's densify.matcher)");
  app.add_option("--mode", o.mode, "incremental (keyframe by keyframe, background) or batch")
      ->check(CLI::IsMember({"incremental", "batch"}))
      ->capture_default_str();
  app.add_flag("--realtime", o.realtime, "incremental: feed keyframes at their timestamps (camera pace)");
  app.add_option("--slowdown", o.slowdown,
                 "with --realtime: stretch the timestamps by this factor (a slower sweep, or a faster densifier)")
      ->check(CLI::Range(0.01, 1000.0))
      ->capture_default_str();
  app.add_option("--coverage-distance", o.coverage_distance, "mm; default 1 % of the median scene depth");
  app.add_option("--output-cloud", o.output_cloud, "write the final (post-processed) cloud (PLY)");
  app.add_option("--output-fused", o.output_fused, "write the fused cloud before post-processing (PLY)");
  app.add_flag("--no-postprocess", o.no_postprocess, "skip post-processing (only the fused cloud)");
  app.add_flag("--compare-whole", o.compare_whole,
               "also post-process the fused cloud in one piece and report its time and accuracy");
  app.add_option("--json", o.json, "also write the report to this file");
  CLI11_PARSE(app, argc, argv);
  if (o.dataset.empty() && o.generate.empty()) {
    std::cerr << "qdslam-bench-dense: give --dataset DIR or --generate DIR\n";
    return 1;
  }
  try {
    return run(o);
  } catch (const Error& e) {
    std::cerr << "qdslam-bench-dense: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "qdslam-bench-dense: unexpected error: " << e.what() << "\n";
    return 1;
  }
}
