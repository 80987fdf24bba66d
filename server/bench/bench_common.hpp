// What the endpoint benchmarks (qdslam-bench-igtl, qdslam-bench-viewer) share: latency summaries,
// a sink that drops everything (DDS's place in pipeline runs), the rotated rounds of the stall
// comparison, and their command line and JSON output.
#pragma once

#include <CLI/CLI.hpp>
#include <algorithm>
#include <functional>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "core/base/stage_stats.hpp"
#include "core/dense/plugin_registry.hpp"
#include "server/pipeline/publish_sink.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"
#include "server/server_config.hpp"

namespace qdslam::server::bench {

// n, p50_ms, p99_ms, max_ms of the samples.
inline nlohmann::json summary(std::vector<double> ms) {
  nlohmann::json j;
  j["n"] = ms.size();
  if (ms.empty()) return j;
  j["p50_ms"] = percentile(ms, 0.5);
  j["p99_ms"] = percentile(ms, 0.99);
  j["max_ms"] = *std::max_element(ms.begin(), ms.end());
  return j;
}

// A sink that takes everything and keeps nothing.
class NullSink final : public PublishSink {
 public:
  void pose(const StampedPose&) override {}
  void keyframes(double, const Trajectory&) override {}
  void sparse_map(double, std::shared_ptr<const PointCloud>) override {}
  void dense_cloud(double, std::shared_ptr<const PointCloud>) override {}
  void status(const transport::Status&) override {}
};

// `count` poses at `rate` Hz, each stamped with the steady clock's seconds at its sending (the
// clients subtract it from their arrival time), moving along x.
inline void publish_poses(int count, double rate, const std::function<void(double, const SE3d&)>& publish) {
  const auto period = std::chrono::duration<double>(1.0 / rate);
  auto next = std::chrono::steady_clock::now();
  for (int i = 0; i < count; ++i) {
    SE3d T = SE3d::Identity();
    T.translation() = Eigen::Vector3d(i, 0, 0);
    publish(steady_seconds(), T);
    next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(period);
    std::this_thread::sleep_until(next);
  }
}

// A coloured cloud of `points` points on a grid (the cloud-delivery parts).
inline std::shared_ptr<PointCloud> grid_cloud(std::size_t points) {
  auto cloud = std::make_shared<PointCloud>();
  for (std::size_t i = 0; i < points; ++i) {
    cloud->points.emplace_back(static_cast<float>(i % 1000), static_cast<float>(i / 1000), 100.0f);
    cloud->colors.push_back(Rgb{static_cast<std::uint8_t>(i), 100, 200});
  }
  return cloud;
}

// The stall runs' server config: `sequence` read as fast as tracking goes with sequential mapping
// (every case does the same work), no post-processing plugins.
inline ServerConfig stall_run_config(const std::string& sequence) {
  ServerConfig cfg;
  cfg.source.kind = "dataset";
  cfg.source.path = sequence;
  cfg.source.pace = "fast";
  cfg.pipeline.mapping = "sequential";
  cfg.slam.postprocess.outlier_filter = "none";
  cfg.slam.postprocess.denoiser = "none";
  return cfg;
}

// Runs the server pipeline on `cfg` into `sink` to the end; the tracking thread's CPU per frame.
inline std::vector<double> tracking_cpu_of_run(const ServerConfig& cfg, PublishSink& sink) {
  OpenedSource opened = open_source(cfg);
  ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, &PluginRegistry::instance());
  std::vector<double> cpu;
  p.on_frame_timing([&cpu](const FrameTiming& t) { cpu.push_back(t.track_cpu_ms); });
  p.start();
  if (p.wait() != RunOutcome::kFinished) throw Error("the pipeline run failed: " + p.failure());
  return cpu;
}

// Runs run(case) `rounds` times per case, the order rotated each round (so that a machine getting
// slower or faster during the runs favours no case), and summarises the samples per case with
// the change of p50 and p99 against the first case.
inline nlohmann::json compare_cases(const std::vector<std::string>& cases, int rounds,
                                    const std::function<std::vector<double>(const std::string&)>& run) {
  std::map<std::string, std::vector<double>> samples;
  for (int r = 0; r < rounds; ++r) {
    for (std::size_t k = 0; k < cases.size(); ++k) {
      const std::string& c = cases[(k + static_cast<std::size_t>(r)) % cases.size()];
      const auto v = run(c);
      samples[c].insert(samples[c].end(), v.begin(), v.end());
      std::cerr << "round " << r + 1 << "/" << rounds << " " << c << ": " << v.size() << " frames\n";
    }
  }
  nlohmann::json j;
  const nlohmann::json base = summary(samples[cases.front()]);
  for (const auto& c : cases) {
    nlohmann::json s = summary(samples[c]);
    if (c != cases.front()) {
      s["p50_change"] = s["p50_ms"].get<double>() / base["p50_ms"].get<double>() - 1.0;
      s["p99_change"] = s["p99_ms"].get<double>() / base["p99_ms"].get<double>() - 1.0;
    }
    j[c] = s;
  }
  return j;
}

// The parts of an endpoint benchmark: latency(poses, rate), clouds(count, points), and one
// pipeline run on `sequence` with no client ("none"), a reading one ("normal") or one that never
// reads ("stalled"), returning the tracking thread's CPU per frame.
struct EndpointBench {
  std::function<nlohmann::json(int, double)> latency;
  std::function<nlohmann::json(int, std::size_t)> clouds;
  std::function<std::vector<double>(const std::string&, const std::string&)> pipeline_run;
};

// main() of an endpoint benchmark: the options, the parts asked for, JSON on stdout.
inline int endpoint_bench_main(int argc, char** argv, const std::string& name, const std::string& description,
                               const EndpointBench& b) {
  CLI::App app{name + ": " + description};
  int poses = 2000, cloud_count = 5, rounds = 3;
  double rate = 100.0;
  std::size_t cloud_points = 1000000;
  std::string sequence;
  std::vector<std::string> parts = {"latency", "cloud", "stall"};
  app.add_option("--poses", poses, "poses for the latency part")->check(CLI::Range(1, 1000000));
  app.add_option("--rate", rate, "pose rate (Hz)")->check(CLI::Range(1.0, 10000.0));
  app.add_option("--clouds", cloud_count, "clouds for the cloud part")->check(CLI::Range(1, 100));
  app.add_option("--cloud-points", cloud_points, "points per cloud")->check(CLI::Range(1, 50000000));
  app.add_option("--sequence", sequence, "recorded sequence for the stall part (e.g. a qdslam-synth folder)");
  app.add_option("--rounds", rounds, "stall part: runs per case")->check(CLI::Range(1, 100));
  app.add_option("--parts", parts, "which parts to run")->check(CLI::IsMember({"latency", "cloud", "stall"}));
  CLI11_PARSE(app, argc, argv);
  set_log_level("warn");
  try {
    nlohmann::json out;
    for (const auto& part : parts) {
      std::cerr << "== " << part << "\n";
      if (part == "latency") out["pose_latency"] = b.latency(poses, rate);
      if (part == "cloud") out["cloud_delivery"] = b.clouds(cloud_count, cloud_points);
      if (part == "stall") {
        if (sequence.empty()) throw Error("the stall part needs --sequence");
        out["stall_tracking_cpu"] = compare_cases({"none", "normal", "stalled"}, rounds,
                                                  [&](const std::string& c) { return b.pipeline_run(sequence, c); });
      }
    }
    std::cout << out.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::cerr << name << ": " << e.what() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace qdslam::server::bench
