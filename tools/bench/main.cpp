// qdslam-bench: tracking and local-mapping cost at several resolutions on synthetic sequences,
// with mapping running on its own thread (threaded mode), plus the accuracy of each run.
// A benchmark program, not a test: it reports numbers and asserts nothing.
#include <CLI/CLI.hpp>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <mutex>
#include <thread>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/eval/trajectory_eval.hpp"
#include "core/io/frame_source.hpp"
#include "core/pipeline/refined_trajectory.hpp"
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

// Per-step CPU times of the stages' threads: unlike wall time, not inflated by other processes.
// The steps in the order a frame goes through them; "total" is the whole frame, "pose" is the
// pose optimisations' share of "motion" and "local_map".
struct CpuTimes {
  struct Step {
    const char* name;
    std::function<double(const TrackingProfile&)> of;
    std::vector<double> samples;
  };
  std::vector<Step> steps{
      {"preprocess", [](const TrackingProfile& p) { return p.frame.preprocess_ms; }, {}},
      {"pyramid", [](const TrackingProfile& p) { return p.frame.orb.pyramid_ms; }, {}},
      {"equalise", [](const TrackingProfile& p) { return p.frame.orb.equalise_ms; }, {}},
      {"fast", [](const TrackingProfile& p) { return p.frame.orb.fast_ms; }, {}},
      {"spread", [](const TrackingProfile& p) { return p.frame.orb.spread_ms; }, {}},
      {"orientation", [](const TrackingProfile& p) { return p.frame.orb.orientation_ms; }, {}},
      {"descriptors", [](const TrackingProfile& p) { return p.frame.orb.descriptor_ms; }, {}},
      {"orb", [](const TrackingProfile& p) { return p.frame.orb_ms; }, {}},
      {"frame_rest", [](const TrackingProfile& p) { return p.frame.rest_ms; }, {}},
      {"frame", [](const TrackingProfile& p) { return p.frame_ms; }, {}},
      {"motion", [](const TrackingProfile& p) { return p.motion_ms; }, {}},
      {"local_map", [](const TrackingProfile& p) { return p.local_map_ms; }, {}},
      {"pose", [](const TrackingProfile& p) { return p.pose_ms; }, {}},
      {"other", [](const TrackingProfile& p) { return p.other_ms; }, {}},
      {"total", [](const TrackingProfile& p) { return p.total_ms; }, {}},
  };
  void add(const TrackingProfile& p) {
    for (auto& s : steps) s.samples.push_back(s.of(p));
  }
  nlohmann::json json() const {
    nlohmann::json j;
    for (const auto& s : steps) j[s.name] = timing_summary(s.samples);
    return j;
  }
};

struct MappingCpuTimes {
  std::mutex mutex;  // filled on the mapping thread
  std::vector<double> total, insert, triangulate, fuse, ba, cull, snapshot;
  void add(const MappingProfile& p) {
    std::lock_guard lock(mutex);
    total.push_back(p.total_ms);
    insert.push_back(p.insert_ms);
    triangulate.push_back(p.triangulate_ms);
    fuse.push_back(p.fuse_ms);
    ba.push_back(p.ba_ms);
    cull.push_back(p.cull_ms);
    snapshot.push_back(p.snapshot_ms);
  }
  nlohmann::json json() {
    std::lock_guard lock(mutex);
    return {{"total", timing_summary(total)}, {"insert", timing_summary(insert)},
            {"triangulate", timing_summary(triangulate)}, {"fuse", timing_summary(fuse)},
            {"bundle_adjustment", timing_summary(ba)}, {"cull_keyframes", timing_summary(cull)},
            {"snapshot", timing_summary(snapshot)}};
  }
};

nlohmann::json run_one(const fs::path& dir, const SystemConfig& config, bool paced, RunMode mode) {
  auto source = open_dataset(dir.string(), DatasetFormat::kAuto);
  const PinholeCamera camera(*source->calibration());
  SlamSystem slam(config, camera, mode);
  MappingCpuTimes mapping_cpu;
  slam.on_mapping_output([&mapping_cpu](const MappingOutput& m) {
    if (m.keyframe != kNoId) mapping_cpu.add(m.cpu);
  });
  const cv::Mat mask = source->fov_mask();
  RefinedTrajectory est;
  Trajectory gt;
  CpuTimes tracking_cpu;
  std::size_t frames = 0;
  const auto start = std::chrono::steady_clock::now();
  while (auto f = source->next()) {
    if (paced) {
      // A recording without a rate (frames numbered, not timed) plays at the default rate, as
      // qdslam-run's default.
      const double fps = source->fps() > 0 ? source->fps() : kDefaultFrameRate;
      std::this_thread::sleep_until(start + std::chrono::duration<double>(static_cast<double>(frames) / fps));
    }
    const TrackingOutput out = slam.track(f->image, f->index, f->timestamp, mask);
    est.add(out);
    if (f->T_w_c_gt) gt.push_back({f->timestamp, *f->T_w_c_gt});
    if (!out.skipped) tracking_cpu.add(out.cpu);
    ++frames;
  }
  slam.flush();
  const StageTimings t = slam.timings();
  nlohmann::json j;
  j["keyframes_requested"] = slam.keyframes_requested();
  j["tracking_cpu"] = tracking_cpu.json();
  j["local_mapping_cpu_per_keyframe"] = mapping_cpu.json();
  j["sequence"] = dir.string();
  j["width"] = camera.width();
  j["height"] = camera.height();
  j["frames"] = frames;
  const MapSnapshotPtr final_map = slam.final_snapshot();
  j["frames_tracked"] = est.frame_indices(final_map).size();
  j["frames_tracked_other_maps"] = est.size() - est.frame_indices(final_map).size();
  j["tracking"] = timing_summary(t.tracking_ms);
  j["local_mapping_per_keyframe"] = timing_summary(t.mapping_ms);
  if (const auto& map = final_map) {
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
    // Every frame re-anchored on its keyframe's final pose (qdslam-run's trajectory.tum), and as
    // tracked live.
    const auto all = evaluate_trajectory(est.compose(final_map), gt);
    j["ate_rmse_percent_of_path"] = all.ate_rmse_percent;
    j["ate_rmse"] = all.ate.rmse;
    j["ate_live_rmse_percent_of_path"] = evaluate_trajectory(est.live(final_map), gt).ate_rmse_percent;
  } catch (const Error& e) {
    j["ate_error"] = e.what();
  }
  return j;
}

// Median, min and max over repeated runs of one number picked from each run's result.
nlohmann::json spread(const std::vector<nlohmann::json>& runs, const std::function<double(const nlohmann::json&)>& pick) {
  std::vector<double> v;
  for (const auto& r : runs) v.push_back(pick(r));
  std::sort(v.begin(), v.end());
  if (v.empty()) return {};
  const double median = v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  return {{"median", median}, {"min", v.front()}, {"max", v.back()}};
}

double ms_of(const nlohmann::json& j, const char* stage, const char* key) {
  return j.contains(stage) ? j[stage].value(key, 0.0) : 0.0;
}

void print_run(const std::string& name, const nlohmann::json& j) {
  std::cout << name << ": tracking p50 " << ms_of(j, "tracking", "p50_ms") << " ms, p99 "
            << ms_of(j, "tracking", "p99_ms") << " ms (CPU p50 " << j["tracking_cpu"]["total"].value("p50_ms", 0.0)
            << ", p99 " << j["tracking_cpu"]["total"].value("p99_ms", 0.0) << " ms; pre-processing p50 "
            << j["tracking_cpu"]["preprocess"].value("p50_ms", 0.0) << ", ORB p50 "
            << j["tracking_cpu"]["orb"].value("p50_ms", 0.0) << " ms); mapping p50 "
            << ms_of(j, "local_mapping_per_keyframe", "p50_ms") << " ms/keyframe (CPU "
            << j["local_mapping_cpu_per_keyframe"]["total"].value("p50_ms", 0.0) << "); tracked " << j["frames_tracked"]
            << "/" << j["frames"] << "; keyframes " << j.value("keyframes", 0) << " of "
            << j.value("keyframes_requested", 0) << " requested; ATE " << j.value("ate_rmse_percent_of_path", -1.0)
            << " %, keyframe ATE " << j.value("keyframe_ate_rmse_percent_of_path", -1.0) << " % of path" << std::endl;
  // The per-step table: means add up (orb = pyramid + ... + descriptors, frame = preprocess + orb +
  // frame_rest, total = frame + motion + local_map + other); p50 and p99 show the spread.
  std::cout << "  tracking CPU per frame (ms):  step         mean     p50     p99\n";
  for (const auto& step : CpuTimes{}.steps) {
    const auto& v = j["tracking_cpu"][step.name];
    std::cout << "    " << std::left << std::setw(12) << step.name << std::right << std::fixed << std::setprecision(3)
              << std::setw(8) << v.value("mean_ms", 0.0) << std::setw(8) << v.value("p50_ms", 0.0) << std::setw(8)
              << v.value("p99_ms", 0.0) << "\n";
  }
  std::cout << std::defaultfloat << std::setprecision(6) << std::flush;
}

}  // namespace

int main(int argc, char** argv) {
  qdslam::keep_freed_memory_for_reuse();  // as qdslam-run and qdslam-server
  CLI::App app{
      "Benchmark tracking (per frame) and local mapping (per keyframe) on synthetic sequences or a data set, "
      "without densification (as qdslam-run --no-dense)"};
  std::vector<std::string> resolutions{"640x480", "1280x720", "1600x900"};
  std::string work = "out/bench", json_out, config_path, dataset, mode_name = "threaded";
  int frames = 300, repeat = 1;
  std::uint64_t seed = 1;
  bool fast = false;
  app.add_option("--resolutions", resolutions, "WIDTHxHEIGHT list");
  app.add_option("--frames", frames, "frames per sequence")->check(CLI::Range(10, 100000));
  app.add_option("--seed", seed, "synthetic scene seed");
  app.add_option("--work", work, "folder for the generated sequences (reused when present)");
  app.add_option("--dataset", dataset, "run on this data set (any qdslam-run format) instead of synthetic sequences");
  app.add_option("--config", config_path, "qdslam config YAML");
  app.add_option("--json", json_out, "write the results as JSON here");
  app.add_option("--repeat", repeat, "runs per sequence; with more than one, the spread (median, min, max) is reported")
      ->check(CLI::Range(1, 1000));
  app.add_option("--mode", mode_name, "threaded (mapping on its own thread) or sequential")
      ->check(CLI::IsMember({"threaded", "sequential"}));
  app.add_flag("--as-fast-as-possible", fast, "do not pace frames at the data set's rate (mapping then lags behind)");
  CLI11_PARSE(app, argc, argv);
  try {
    SystemConfig config = config_path.empty() ? SystemConfig{} : load_system_config(config_path);
    // Tracking and mapping only, as `qdslam-run --no-dense` runs them: with densification enabled
    // the keyframes would keep their images for a densifier that never comes, and every frame
    // would fault in new memory (the pre-processing's time then doubles at 1920x1080).
    config.densify.enabled = false;
    const RunMode mode = mode_name == "threaded" ? RunMode::kThreaded : RunMode::kSequential;
    set_log_level("warn");
    std::vector<std::pair<std::string, fs::path>> sequences;
    if (!dataset.empty()) {
      if (!fs::exists(dataset)) throw IoError("--dataset " + dataset + ": no such file or folder");
      sequences.emplace_back(fs::path(dataset).filename().string(), dataset);
    } else {
      for (const auto& rs : resolutions) sequences.emplace_back(rs, ensure_sequence(work, parse_resolution(rs), frames, seed));
    }
    nlohmann::json results = nlohmann::json::array();
    for (const auto& [name, dir] : sequences) {
      std::vector<nlohmann::json> runs;
      for (int i = 0; i < repeat; ++i) {
        std::cerr << "running " << name << " (" << mode_name << (fast ? "" : ", paced") << ") " << i + 1 << "/" << repeat
                  << " ..." << std::endl;
        runs.push_back(run_one(dir, config, !fast, mode));
        print_run(name, runs.back());
      }
      if (repeat == 1) {
        results.push_back(runs.front());
        continue;
      }
      nlohmann::json s;
      s["sequence"] = dir.string();
      s["mode"] = mode_name;
      s["runs"] = runs;
      nlohmann::json sp;
      sp["frames_tracked"] = spread(runs, [](const auto& j) { return j.value("frames_tracked", 0.0); });
      sp["keyframes"] = spread(runs, [](const auto& j) { return j.value("keyframes", 0.0); });
      sp["ate_rmse_percent_of_path"] = spread(runs, [](const auto& j) { return j.value("ate_rmse_percent_of_path", -1.0); });
      sp["keyframe_ate_rmse_percent_of_path"] =
          spread(runs, [](const auto& j) { return j.value("keyframe_ate_rmse_percent_of_path", -1.0); });
      sp["tracking_p50_ms"] = spread(runs, [](const auto& j) { return ms_of(j, "tracking", "p50_ms"); });
      sp["tracking_p99_ms"] = spread(runs, [](const auto& j) { return ms_of(j, "tracking", "p99_ms"); });
      sp["tracking_cpu_p50_ms"] = spread(runs, [](const auto& j) { return j["tracking_cpu"]["total"].value("p50_ms", 0.0); });
      sp["tracking_cpu_p99_ms"] = spread(runs, [](const auto& j) { return j["tracking_cpu"]["total"].value("p99_ms", 0.0); });
      sp["mapping_p50_ms"] = spread(runs, [](const auto& j) { return ms_of(j, "local_mapping_per_keyframe", "p50_ms"); });
      s["spread"] = sp;
      std::cout << name << " over " << repeat << " runs (median [min, max]):";
      for (const auto& [key, v] : sp.items())
        std::cout << "\n  " << key << " " << v.value("median", 0.0) << " [" << v.value("min", 0.0) << ", "
                  << v.value("max", 0.0) << "]";
      std::cout << std::endl;
      results.push_back(s);
    }
    if (!json_out.empty()) std::ofstream(json_out) << results.dump(2) << "\n";
  } catch (const Error& e) {
    std::cerr << "qdslam-bench: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
