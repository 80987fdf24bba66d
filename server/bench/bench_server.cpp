// qdslam-bench-server: a recording replayed through the server's real pipeline (capture, decode,
// tracking, local mapping, densification, post-processing; a sink in DDS's place), paced like a
// camera, several times, with the figures the OR engineer asks of the dense cloud: how long after
// the last frame the final cloud is published, how far the published cloud lags the camera during
// the sweep, the CPU per keyframe pair, each stage's share of the CPU, tracking's per-frame time,
// and the cloud's accuracy (against the data set's surface when it has one, else the held-out-view
// check). Each figure is reported per run and as median [min, max] over the runs. The frames are
// decoded before the replay starts (source.preload), as a camera hands over decoded frames;
// --decode-live measures the replay with the file decoding on the capture thread.
#include <sys/resource.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/base/stage_clock.hpp"
#include "core/base/stage_stats.hpp"
#include "core/dense/plugin_registry.hpp"
#include "core/eval/cloud_eval.hpp"
#include "core/eval/trajectory_eval.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "server/bench/bench_common.hpp"
#include "server/pipeline/dense_controller.hpp"
#include "server/pipeline/publish_sink.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"
#include "server/server_config.hpp"
#include "transport/hugepage_malloc.hpp"

namespace qdslam::server::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// What the subscribers would have received, with the steady-clock time of each cloud.
class MeasuringSink final : public PublishSink {
 public:
  struct Cloud {
    Clock::time_point at;
    std::shared_ptr<const PointCloud> cloud;
  };
  void pose(const StampedPose& p) override {
    std::lock_guard lock(mutex_);
    poses_.push_back(p);
  }
  void keyframes(double, const Trajectory&) override {}
  void sparse_map(double, std::shared_ptr<const PointCloud>) override {}
  void dense_cloud(double, std::shared_ptr<const PointCloud> cloud) override {
    std::lock_guard lock(mutex_);
    clouds_.push_back({Clock::now(), std::move(cloud)});
  }
  void status(const transport::Status&) override {}
  Trajectory poses() const {
    std::lock_guard lock(mutex_);
    return poses_;
  }
  std::vector<Cloud> clouds() const {
    std::lock_guard lock(mutex_);
    return clouds_;
  }

 private:
  mutable std::mutex mutex_;
  Trajectory poses_;
  std::vector<Cloud> clouds_;
};

// The process's resident memory now (/proc/self/statm: resident pages), in MB; 0 if unreadable.
double rss_mb() {
  std::ifstream f("/proc/self/statm");
  double size = 0, resident = 0;
  if (!(f >> size >> resident)) return 0.0;
  return resident * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
}

// Least-squares slope of y over x; 0 with fewer than two distinct x.
double slope(const std::vector<std::pair<double, double>>& xy) {
  if (xy.size() < 2) return 0.0;
  double sx = 0, sy = 0;
  for (const auto& [x, y] : xy) sx += x, sy += y;
  const double n = static_cast<double>(xy.size()), mx = sx / n, my = sy / n;
  double sxx = 0, sxy = 0;
  for (const auto& [x, y] : xy) sxx += (x - mx) * (x - mx), sxy += (x - mx) * (y - my);
  return sxx > 0 ? sxy / sxx : 0.0;
}

// Samples the resident memory, the frames captured, the map's keyframes and the dense cloud's
// points twice a second while a run goes on: the memory's course over a long sweep, and whether it
// still grows per frame once the map has stopped growing (or with what: keyframes, points).
class MemorySampler {
 public:
  explicit MemorySampler(const ServerPipeline& p) : p_(p), t0_(Clock::now()) {
    thread_ = std::thread([this] {
      std::unique_lock lock(mutex_);
      do {
        lock.unlock();
        const transport::Status st = p_.status();
        const json sample = {{"t_s", ms_between(t0_, Clock::now()) / 1e3},
                             {"frames", p_.frames_captured()},
                             {"keyframes", st.keyframes},
                             {"dense_points", st.dense_points},
                             {"rss_mb", rss_mb()}};
        lock.lock();
        samples_.push_back(sample);
      } while (!wake_.wait_for(lock, std::chrono::milliseconds(500), [this] { return stop_; }));
    });
  }
  ~MemorySampler() { stop(); }
  json stop() {
    {
      std::lock_guard lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
    return samples_;
  }

 private:
  const ServerPipeline& p_;
  const Clock::time_point t0_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  json samples_ = json::array();
  std::thread thread_;
};

// The memory series' summary: RSS at the last frame, and the growth per 1000 frames of the RSS,
// the keyframes and the dense cloud's points over the second half of the sweep (linear fits).
json memory_summary(const json& series) {
  json j;
  std::uint64_t last = 0;
  for (const json& s : series) last = std::max(last, s["frames"].get<std::uint64_t>());
  if (last == 0) return j;
  std::vector<std::pair<double, double>> rss, kf, pts;
  double at_last = 0;
  for (const json& s : series) {
    const auto f = s["frames"].get<std::uint64_t>();
    if (f == last && at_last == 0) at_last = s["rss_mb"].get<double>();
    if (2 * f < last || f == last) continue;  // the second half, while frames still come
    rss.emplace_back(static_cast<double>(f), s["rss_mb"].get<double>());
    kf.emplace_back(static_cast<double>(f), s["keyframes"].get<double>());
    pts.emplace_back(static_cast<double>(f), s["dense_points"].get<double>());
  }
  j["rss_at_last_frame_mb"] = at_last;
  j["rss_growth_mb_per_1000_frames"] = 1000.0 * slope(rss);
  j["keyframe_growth_per_1000_frames"] = 1000.0 * slope(kf);
  j["dense_point_growth_per_1000_frames"] = 1000.0 * slope(pts);
  return j;
}

double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // kB on Linux
}

// The cloud against the data set's surface (synthetic sequences: surface.ply, groundtruth.tum),
// aligned as qdslam-eval cloud does: the Sim3 of the published poses to the ground truth, then ICP;
// only surface seen by two views or more counts for the coverage.
json accuracy(const fs::path& dataset, const Trajectory& poses, const PointCloud& cloud) {
  json j;
  const fs::path mesh_file = dataset / "surface.ply", gt_file = dataset / "groundtruth.tum";
  if (!fs::exists(mesh_file) || !fs::exists(gt_file)) {
    j["skipped"] = "no surface.ply and groundtruth.tum in the data set";
    return j;
  }
  try {
    const TrajectoryEvalResult traj = evaluate_trajectory(poses, read_tum(gt_file.string()));
    j["ate_percent_of_path"] = traj.ate_rmse_percent;
    CloudEvalOptions o;
    o.initial = traj.alignment;
    o.min_views = 2;
    const CloudEvalResult r = evaluate_cloud(cloud, read_ply_mesh(mesh_file.string()), o);
    j["rmse"] = r.distance.rmse;
    j["rmse_below_p85"] = r.rmse_below_p85;
    j["fraction_within"] = r.fraction_within;
    j["coverage"] = r.coverage.fraction;
  } catch (const Error& e) {
    j["error"] = e.what();
  }
  return j;
}

json one_run(const ServerConfig& cfg, const fs::path& dataset, bool evaluate) {
  const double cpu0 = process_cpu_ms();
  MeasuringSink sink;
  OpenedSource opened = open_source(cfg);
  const std::string source = opened.source->description();  // with the preloaded frames' size
  ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, &PluginRegistry::instance());
  std::vector<double> track_ms, track_cpu_ms;
  Clock::time_point last_frame{}, first_frame{};
  p.on_frame_timing([&](const FrameTiming& t) {
    // On the tracking thread only: no lock needed until wait() has returned.
    const auto now = Clock::now();
    if (track_ms.empty()) first_frame = now;
    last_frame = now;
    track_ms.push_back(t.track_ms);
    track_cpu_ms.push_back(t.track_cpu_ms);
  });
  p.start();
  MemorySampler memory(p);
  const RunOutcome outcome = p.wait();
  const json memory_series = memory.stop();
  if (outcome != RunOutcome::kFinished) throw Error("the pipeline run did not finish: " + p.failure());
  const transport::Status status = p.status();
  json j;
  j["source"] = source;
  j["frames"] = p.frames_captured();
  j["frames_dropped"] = p.frames_dropped();
  j["frames_tracked"] = p.frames_tracked();
  j["poses"] = p.poses_published();
  j["sweep_s"] = ms_between(first_frame, last_frame) / 1e3;
  j["tracking_wall"] = summary(track_ms);
  j["tracking_cpu"] = summary(track_cpu_ms);
  j["maps"] = status.maps;
  j["keyframes"] = status.keyframes;
  j["maps_merged"] = status.maps_merged;

  const std::vector<MeasuringSink::Cloud> clouds = sink.clouds();
  DenseController* dense = p.dense();
  const auto final_cloud = dense ? dense->final_cloud() : nullptr;
  const auto final_it = std::find_if(clouds.begin(), clouds.end(), [&](const MeasuringSink::Cloud& c) {
    return final_cloud && c.cloud == final_cloud;
  });
  if (final_it != clouds.end()) {
    j["final_cloud_after_last_frame_ms"] = ms_between(last_frame, final_it->at);
    j["final_points"] = final_it->cloud->size();
  }
  j["progressive_clouds"] = std::count_if(clouds.begin(), clouds.end(), [&](const MeasuringSink::Cloud& c) {
    return c.at <= last_frame && c.cloud != final_cloud;
  });
  if (dense) {
    const DensifyStats d = dense->stats();
    j["pairs"] = d.pairs_done;
    // Wall time per pair (feature search, propagation, refinement), not CPU: the refinement runs
    // in parallel inside a pair, and under contention a pair's wall time exceeds its CPU.
    j["pair_ms"] = d.pairs_done ? (d.feature_ms + d.propagation_ms) / static_cast<double>(d.pairs_done) : 0.0;
    j["finish_pairs"] = d.finish_pairs;
    // Where the densifier's background threads spent their wall time: the pairs, the fusion
    // updates after them (and how many keyframes those checked and binned again), the hook (the
    // growing cloud's post-processing).
    j["background_s"] = {{"pairs", d.background_pair_ms / 1e3},
                         {"fusion", d.background_fusion_ms / 1e3},
                         {"hook", d.background_hook_ms / 1e3}};
    // Background pairs whose work did not last: started on speculation, densified again after a
    // pose moved, dropped from the graph; and those only triangulated again.
    j["pairs_speculative"] = d.pairs_speculative;
    j["pairs_redone"] = d.pairs_redone;
    j["pairs_dropped"] = d.pairs_dropped;
    j["pairs_retriangulated"] = d.pairs_retriangulated;
    // finish_exploration's densifier steps (wall): the pairs left, the wait for the background's
    // last pair, the last fusion update, the cloud out of the voxels.
    j["finish_steps_s"] = {{"pairs", d.finish_pairs_ms / 1e3},
                           {"wait", d.finish_wait_ms / 1e3},
                           {"fusion", d.finish_fusion_ms / 1e3},
                           {"cloud", d.finish_cloud_ms / 1e3}};
    // Around them: from the last frame to finish()'s start (local mapping's last keyframes, the
    // last snapshot), and the post-processing of the final cloud after them.
    const DenseResult f = dense->last_finish();
    if (f.started != Clock::time_point{}) {
      j["finish_steps_s"]["before"] = ms_between(last_frame, f.started) / 1e3;
      j["finish_steps_s"]["postprocess"] = f.postprocess_ms / 1e3;
    }
    j["fusion_updates"] = d.fusion_updates;
    j["fusion_keyframes"] = d.fusion_keyframes;
    j["cloud_lag"] = summary(d.cloud_lag_ms);
    j["published_lag"] = summary(d.published_lag_ms);
  }
  // This run's share of the process's CPU (the status row "process" counts since the start).
  const double process_cpu = (process_cpu_ms() - cpu0) / 1e3;
  j["cpu_s"] = process_cpu;
  for (const auto& s : status.stages)
    if (s.cpu_s > 0.0 && s.name != "process" && process_cpu > 0.0) j["cpu_share"][s.name] = s.cpu_s / process_cpu;
  j["held_out"] = {{"agreeing_fraction", status.dense_agreement},
                   {"median_relative", status.dense_median_relative},
                   {"coverage", status.dense_coverage}};
  if (evaluate && final_cloud) j["accuracy"] = accuracy(dataset, sink.poses(), *final_cloud);
  j["peak_rss_mb"] = peak_rss_mb();  // of the process: the largest run's so far
  j["malloc_hugepages"] = transport::hugepage_malloc_enabled();
  j["memory"] = memory_summary(memory_series);
  j["memory_series"] = memory_series;
  return j;
}

// The value at `path` (a JSON pointer) of every run that has it.
std::vector<double> values(const json& runs, const std::string& path) {
  std::vector<double> v;
  const json::json_pointer ptr(path);
  for (const json& r : runs)
    if (r.contains(ptr) && r.at(ptr).is_number()) v.push_back(r.at(ptr).get<double>());
  return v;
}

json spread(std::vector<double> v) {
  if (v.empty()) return nullptr;
  std::sort(v.begin(), v.end());
  return {{"median", percentile(v, 0.5)}, {"min", v.front()}, {"max", v.back()}, {"runs", v.size()}};
}

const std::vector<std::pair<std::string, std::string>> kFigures = {
    {"final cloud after the last frame (ms)", "/final_cloud_after_last_frame_ms"},
    {"published cloud lag p50 (ms)", "/published_lag/p50_ms"},
    {"published cloud lag p99 (ms)", "/published_lag/p99_ms"},
    {"published cloud lag max (ms)", "/published_lag/max_ms"},
    {"tracking wall p50 (ms)", "/tracking_wall/p50_ms"},
    {"tracking wall p99 (ms)", "/tracking_wall/p99_ms"},
    {"time per pair (ms, wall)", "/pair_ms"},
    {"pairs", "/pairs"},
    // The pairs finish() ran (those pending and those the background was on), where "pairs" is the
    // results stored at the end: two counts of different things, the first can exceed the second.
    {"pairs densified by finish", "/finish_pairs"},
    {"keyframes", "/keyframes"},
    {"densifier background: pairs (s, wall)", "/background_s/pairs"},
    {"densifier background: fusion (s, wall)", "/background_s/fusion"},
    {"densifier background: hook (s, wall)", "/background_s/hook"},
    {"finish: from the last frame to its start (s)", "/finish_steps_s/before"},
    {"finish: pairs left (s, wall)", "/finish_steps_s/pairs"},
    {"finish: last fusion (s, wall)", "/finish_steps_s/fusion"},
    {"finish: post-processing (s, wall)", "/finish_steps_s/postprocess"},
    {"pairs started on speculation", "/pairs_speculative"},
    {"pairs densified again", "/pairs_redone"},
    {"pairs dropped from the graph", "/pairs_dropped"},
    {"pairs triangulated again", "/pairs_retriangulated"},
    {"fusion updates", "/fusion_updates"},
    {"keyframe fusions in them", "/fusion_keyframes"},
    {"final points", "/final_points"},
    {"frames dropped", "/frames_dropped"},
    {"process CPU (s)", "/cpu_s"},
    {"tracking CPU share", "/cpu_share/tracking"},
    {"local mapping CPU share", "/cpu_share/local_mapping"},
    {"densifier CPU share", "/cpu_share/densify"},
    {"held-out agreement", "/held_out/agreeing_fraction"},
    {"held-out coverage", "/held_out/coverage"},
    {"cloud RMSE (scene units)", "/accuracy/rmse"},
    {"cloud coverage", "/accuracy/coverage"},
    {"ATE (% of path)", "/accuracy/ate_percent_of_path"},
    {"peak RSS (MB)", "/peak_rss_mb"},
    {"RSS at the last frame (MB)", "/memory/rss_at_last_frame_mb"},
    {"RSS growth, 2nd half (MB / 1000 frames)", "/memory/rss_growth_mb_per_1000_frames"},
    {"keyframes growth, 2nd half (/ 1000 fr.)", "/memory/keyframe_growth_per_1000_frames"},
    {"dense points growth, 2nd half (/ 1000 fr.)", "/memory/dense_point_growth_per_1000_frames"},
};

int run(int argc, char** argv) {
  CLI::App app{
      "qdslam-bench-server: replays a recording through the server's pipeline, paced like a camera, N times; "
      "reports the final cloud's delay after the last frame, the published cloud's lag, CPU per pair and per "
      "stage, tracking times and the cloud's accuracy (median [min, max] over the runs)"};
  std::string dataset, config_file, calibration, json_out;
  int repeat = 3, max_frames = 0;
  double speed = 1.0;
  bool no_eval = false, decode_live = false;
  std::string log_level = "warn";
  app.add_option("--dataset", dataset, "recording folder (qdslam-synth output, TUM-style, KITTI, sinus)")
      ->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--config", config_file, "server config YAML (as qdslam-server --config); source.* is overridden")
      ->check(CLI::ExistingFile);
  app.add_option("--calibration", calibration, "calibration file (default: the data set's own)")
      ->check(CLI::ExistingFile);
  app.add_option("--repeat", repeat, "runs")->check(CLI::Range(1, 100));
  app.add_option("--frames", max_frames, "stop after N frames (0 = all)")->check(CLI::Range(0, 1000000));
  app.add_option("--speed", speed, "replay at this multiple of the recorded frame rate")->check(CLI::Range(0.05, 20.0));
  app.add_flag("--no-eval", no_eval, "skip the comparison with the data set's surface");
  app.add_flag("--decode-live", decode_live,
               "decode the image files while the replay is paced, as qdslam-server replaying a folder does (default: "
               "every frame decoded before the replay starts, as a camera delivers decoded frames; the peak RSS then "
               "includes them)");
  app.add_option("--json", json_out, "write every run and the spread as JSON here");
  app.add_option("--log-level", log_level, "the pipeline's log messages from this level on (info: its steps, timed)")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
  CLI11_PARSE(app, argc, argv);
  set_log_level(log_level);
  try {
    ServerConfig cfg;
    if (!config_file.empty()) {
      // The file's source section is this replay's: set before the config's checks read it.
      YAML::Node root;
      try {
        root = YAML::LoadFile(config_file);
      } catch (const YAML::Exception& e) {
        throw ConfigError(config_file + ": not valid YAML: " + e.what());
      }
      if (!root || root.IsNull()) root = YAML::Node(YAML::NodeType::Map);
      root["source"]["kind"] = "dataset";
      root["source"]["path"] = dataset;
      YAML::Emitter out;
      out << root;
      cfg = parse_server_config(out.c_str(), config_file);
    }
    cfg.source.kind = "dataset";
    cfg.source.path = dataset;
    cfg.source.pace = "realtime";
    cfg.source.speed = speed;
    cfg.source.max_frames = max_frames;
    cfg.source.preload = !decode_live;
    if (!calibration.empty()) cfg.source.calibration = calibration;
    cfg.output.save_map_on_exit = cfg.output.save_cloud_on_exit = false;
    cfg.integrations = {};  // no browser view or OpenIGTLink endpoint
    json runs = json::array();
    for (int i = 0; i < repeat; ++i) {
      std::cerr << "run " << i + 1 << "/" << repeat << " on " << dataset << " ..." << std::flush;
      runs.push_back(one_run(cfg, dataset, !no_eval));
      const json& r = runs.back();
      if (i == 0) std::cerr << " " << r.value("source", std::string()) << ";";
      std::cerr << " final cloud " << r.value("final_cloud_after_last_frame_ms", -1.0) << " ms after the last frame, "
                << r.value("pairs", 0) << " pairs\n";
    }
    json out;
    out["dataset"] = dataset;
    out["speed"] = speed;
    out["runs"] = runs;
    std::printf("%-40s %12s %12s %12s\n", "figure", "median", "min", "max");
    for (const auto& [label, path] : kFigures) {
      const json s = spread(values(runs, path));
      out["spread"][path.substr(1)] = s;
      if (s.is_null()) continue;
      std::printf("%-40s %12.4g %12.4g %12.4g\n", label.c_str(), s["median"].get<double>(), s["min"].get<double>(),
                  s["max"].get<double>());
    }
    if (!json_out.empty()) {
      std::ofstream f(json_out);
      if (!f) throw IoError("cannot write '" + json_out + "'");
      f << out.dump(2) << "\n";
    }
  } catch (const std::exception& e) {
    std::cerr << "qdslam-bench-server: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace qdslam::server::bench

int main(int argc, char** argv) {
  // The server's memory settings: huge pages for malloc (transport/hugepage_malloc.hpp) and freed
  // buffers kept for reuse (core/base/malloc_tuning.hpp). Without the first, the memory each HD
  // keyframe keeps would be faulted in 4 KB at a time, a cost the server does not have.
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  qdslam::keep_freed_memory_for_reuse();
  return qdslam::server::bench::run(argc, argv);
}
