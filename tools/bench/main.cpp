// qdslam-bench: tracking and local-mapping cost at several resolutions on synthetic sequences,
// with mapping running on its own thread (threaded mode), plus the accuracy of each run.
// A benchmark program, not a test: it reports numbers and asserts nothing.
#include <CLI/CLI.hpp>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <thread>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/eval/trajectory_eval.hpp"
#include "core/io/frame_source.hpp"
#include "core/pipeline/slam_system.hpp"
#include "run_outputs.hpp"
#include "tools/synth/sequence.hpp"

namespace fs = std::filesystem;
using namespace qdslam;

namespace {

struct Resolution {
  int width, height;
};

Resolution parse_resolution(const std::string& s) {
  const auto x = s.find('x');
  try {
    if (x == std::string::npos) throw std::invalid_argument(s);
    return {std::stoi(s.substr(0, x)), std::stoi(s.substr(x + 1))};
  } catch (const std::exception&) {
    throw ConfigError("resolution '" + s + "' is not WIDTHxHEIGHT");
  }
}

// Generates the sequence unless a complete one with the same parameters is already there.
fs::path ensure_sequence(const fs::path& work, Resolution r, int frames, std::uint64_t seed) {
  const fs::path dir = work / ("synth_" + std::to_string(r.width) + "x" + std::to_string(r.height) + "_" +
                               std::to_string(frames) + "_s" + std::to_string(seed));
  if (fs::exists(dir / "groundtruth.tum") && fs::exists(dir / "surface.ply")) return dir;
  synth::SynthConfig c;
  c.output = dir.string();
  c.width = r.width;
  c.height = r.height;
  c.frames = frames;
  c.seed = seed;
  c.command_line = "qdslam-bench";
  log().info("generating {}", dir.string());
  synth::generate_sequence(c, &std::cerr);
  return dir;
}

nlohmann::json run_one(const fs::path& dir, const SystemConfig& config, bool paced) {
  auto source = open_dataset(dir.string(), DatasetFormat::kSynth);
  const PinholeCamera camera(*source->calibration());
  SlamSystem slam(config, camera, ExecutionMode::kThreaded);
  Trajectory est, gt;
  std::size_t frames = 0;
  const auto start = std::chrono::steady_clock::now();
  while (auto f = source->next()) {
    if (paced) {
      std::this_thread::sleep_until(start + std::chrono::duration<double>(static_cast<double>(frames) / source->fps()));
    }
    const TrackingOutput out = slam.track(f->image, f->index, f->timestamp);
    if (out.T_w_c) est.push_back({out.timestamp, *out.T_w_c});
    if (f->T_w_c_gt) gt.push_back({f->timestamp, *f->T_w_c_gt});
    ++frames;
  }
  slam.flush();
  const StageTimings t = slam.timings();
  nlohmann::json j;
  j["sequence"] = dir.string();
  j["width"] = camera.width();
  j["height"] = camera.height();
  j["frames"] = frames;
  j["frames_tracked"] = est.size();
  j["tracking"] = timing_summary(t.tracking_ms);
  j["local_mapping_per_keyframe"] = timing_summary(t.mapping_ms);
  if (const auto map = slam.map()) {
    j["keyframes"] = map->keyframes.size();
    j["landmarks"] = map->landmarks.size();
    try {
      const auto kf = evaluate_trajectory(keyframe_trajectory(*map), gt);
      j["keyframe_ate_rmse_percent_of_path"] = kf.ate_rmse_percent;
      j["keyframe_ate_rmse"] = kf.ate.rmse;
    } catch (const Error& e) {
      j["keyframe_ate_error"] = e.what();
    }
  }
  try {
    const auto all = evaluate_trajectory(est, gt);
    j["ate_rmse_percent_of_path"] = all.ate_rmse_percent;
    j["ate_rmse"] = all.ate.rmse;
  } catch (const Error& e) {
    j["ate_error"] = e.what();
  }
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Benchmark tracking (per frame) and local mapping (per keyframe) on synthetic sequences"};
  std::vector<std::string> resolutions{"640x480", "1280x720", "1600x900"};
  std::string work = "out/bench", json_out, config_path;
  int frames = 300;
  std::uint64_t seed = 1;
  bool fast = false;
  app.add_option("--resolutions", resolutions, "WIDTHxHEIGHT list");
  app.add_option("--frames", frames, "frames per sequence")->check(CLI::Range(10, 100000));
  app.add_option("--seed", seed, "synthetic scene seed");
  app.add_option("--work", work, "folder for the generated sequences (reused when present)");
  app.add_option("--config", config_path, "qdslam config YAML");
  app.add_option("--json", json_out, "write the results as JSON here");
  app.add_flag("--as-fast-as-possible", fast, "do not pace frames at 30 fps (mapping then lags behind)");
  CLI11_PARSE(app, argc, argv);
  try {
    const SystemConfig config = config_path.empty() ? SystemConfig{} : load_system_config(config_path);
    set_log_level("warn");
    nlohmann::json results = nlohmann::json::array();
    for (const auto& rs : resolutions) {
      const Resolution r = parse_resolution(rs);
      const fs::path dir = ensure_sequence(work, r, frames, seed);
      std::cerr << "running " << rs << " ..." << std::endl;
      nlohmann::json j = run_one(dir, config, !fast);
      std::cout << rs << ": tracking p50 " << j["tracking"].value("p50_ms", 0.0) << " ms, p99 "
                << j["tracking"].value("p99_ms", 0.0) << " ms; mapping p50 "
                << j["local_mapping_per_keyframe"].value("p50_ms", 0.0) << " ms/keyframe; tracked "
                << j["frames_tracked"] << "/" << j["frames"] << "; keyframe ATE "
                << j.value("keyframe_ate_rmse_percent_of_path", -1.0) << " % of path" << std::endl;
      results.push_back(j);
    }
    if (!json_out.empty()) std::ofstream(json_out) << results.dump(2) << "\n";
  } catch (const Error& e) {
    std::cerr << "qdslam-bench: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
