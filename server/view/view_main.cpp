// qdslam-view: the browser view of an offline run. Reads qdslam-run's output folder (dense.ply,
// sparse.ply, keyframes.tum, trajectory.tum, summary.json; whichever exist), serves the same page
// as qdslam-server's integrations.viewer, and waits for Ctrl-C (or --duration seconds).
#include <signal.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "server/integrations/viewer/viewer_server.hpp"

namespace {

namespace fs = std::filesystem;
using namespace qdslam;

struct RunData {
  std::shared_ptr<const PointCloud> dense, sparse;
  Trajectory keyframes, trajectory;
  transport::Status status;
};

double number(const nlohmann::json& j, const char* key, double fallback) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : fallback;
}

// The run's summary as the status the page shows: the tracked fraction and ATE as the state's
// reason, each timed step as a stage row.
transport::Status status_of(const fs::path& summary_file, const RunData& run) {
  transport::Status s;
  s.tracking_state = "OFFLINE";
  s.source_state = "finished";
  s.exploration_finished = true;
  s.keyframes = static_cast<std::uint32_t>(run.keyframes.size());
  s.sparse_points = run.sparse ? run.sparse->size() : 0;
  s.dense_points = run.dense ? run.dense->size() : 0;
  if (run.trajectory.size() > 1) {
    const double span = run.trajectory.back().timestamp - run.trajectory.front().timestamp;
    if (span > 0) s.fps = static_cast<double>(run.trajectory.size() - 1) / span;
  }
  std::ifstream f(summary_file);
  if (!f) {
    s.tracking_reason = "no summary.json";
    return s;
  }
  const auto j = nlohmann::json::parse(f, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    s.tracking_reason = summary_file.string() + " is not JSON";
    return s;
  }
  char text[256];
  std::snprintf(text, sizeof text, "%d of %d frames tracked", static_cast<int>(number(j, "frames_tracked", 0)),
                static_cast<int>(number(j, "frames", 0)));
  s.tracking_reason = text;
  if (j.contains("ate") && j["ate"].is_object() && j["ate"].contains("ate_rmse_percent_of_path")) {
    std::snprintf(text, sizeof text, "; ATE %.3f %% of the path", number(j["ate"], "ate_rmse_percent_of_path", 0));
    s.tracking_reason += text;
  }
  if (j.contains("source") && j["source"].is_string()) s.source_message = j["source"].get<std::string>();
  if (j.contains("timing") && j["timing"].is_object())
    for (const auto& [name, t] : j["timing"].items()) {
      if (!t.is_object()) continue;
      transport::StageStatus st;
      st.name = name;
      st.latency_p50_ms = number(t, "p50_ms", 0);
      st.latency_p99_ms = number(t, "p99_ms", 0);
      st.processed = static_cast<std::uint64_t>(number(t, "count", 0));
      s.stages.push_back(st);
    }
  s.map_id = static_cast<std::uint64_t>(number(j, "final_map_id", 0));
  s.maps = static_cast<std::uint32_t>(number(j, "maps", 0));
  s.maps_in_atlas = static_cast<std::uint32_t>(number(j, "maps_in_atlas", 0));
  s.maps_merged = static_cast<std::uint32_t>(number(j, "maps_merged", 0));
  s.loops_closed = static_cast<std::uint32_t>(number(j, "loops_closed", 0));
  if (j.contains("dense") && j["dense"].is_object() && j["dense"].contains("quality")) {
    const auto& q = j["dense"]["quality"];
    s.dense_agreement = number(q, "agreeing_fraction", -1);
    s.dense_median_relative = number(q, "median_relative", -1);
    s.dense_coverage = number(q, "coverage", -1);
  }
  return s;
}

RunData load_run(const fs::path& dir) {
  if (!fs::is_directory(dir))
    throw IoError("qdslam-view: '" + dir.string() + "' is not a folder (a qdslam-run output)");
  RunData run;
  bool any = false;
  const auto cloud = [&](const char* name) -> std::shared_ptr<const PointCloud> {
    const fs::path p = dir / name;
    if (!fs::exists(p)) return nullptr;
    any = true;
    return std::make_shared<const PointCloud>(read_ply_cloud(p.string()));
  };
  run.dense = cloud("dense.ply");
  run.sparse = cloud("sparse.ply");
  for (auto [name, into] : {std::pair{"keyframes.tum", &run.keyframes}, std::pair{"trajectory.tum", &run.trajectory}})
    if (fs::exists(dir / name)) {
      *into = read_tum((dir / name).string());
      any = true;
    }
  if (!any)
    throw IoError("qdslam-view: '" + dir.string() +
                  "' holds none of dense.ply, sparse.ply, keyframes.tum, trajectory.tum (is it a qdslam-run output?)");
  run.status = status_of(dir / "summary.json", run);
  return run;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "qdslam-view: the browser view of an offline run (qdslam-run's output folder): the dense cloud, the sparse "
      "map, the trajectory and keyframes, and the run's summary, in the page qdslam-server serves live. Open the "
      "printed URL in a browser; Ctrl-C ends."};
  std::string run_dir;
  server::ViewerConfig cfg;
  double duration = 0;
  app.add_option("RUN_DIR", run_dir, "qdslam-run output folder")->required();
  app.add_option("--bind", cfg.bind, "IPv4 address to listen on (0.0.0.0 = every interface)")->capture_default_str();
  app.add_option("--port", cfg.port, "TCP port (0 = any free port)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  app.add_option("--max-cloud-points", cfg.max_cloud_points, "thin the dense cloud to this many points (0 = all)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--web-root", cfg.web_root, "folder of the page (default: the installed one)");
  app.add_option("--three-dir", cfg.three_dir, "folder of three.js (Debian's libjs-three)")->capture_default_str();
  app.add_option("--duration", duration, "exit after this many seconds (0 = until Ctrl-C or SIGTERM)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  // Before any thread: SIGINT / SIGTERM are taken by sigtimedwait below, not delivered.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  try {
    const RunData run = load_run(run_dir);
    cfg.enabled = true;
    cfg.send_image = false;
    server::ViewerServer viewer(cfg, "offline", "qdslam-view: " + fs::absolute(run_dir).lexically_normal().string());
    viewer.publish_status(run.status);
    if (run.dense) viewer.publish_dense_cloud(0, run.dense);
    if (run.sparse) viewer.publish_sparse_map(0, run.sparse);
    if (!run.keyframes.empty()) viewer.publish_path(run.keyframes.back().timestamp, run.keyframes);
    if (!run.trajectory.empty()) viewer.publish_pose(run.trajectory.back().timestamp, run.trajectory.back().T_w_c);
    std::cout << "qdslam-view: " << run_dir << ": " << (run.dense ? run.dense->size() : 0) << " dense points, "
              << (run.sparse ? run.sparse->size() : 0) << " sparse points, " << run.keyframes.size()
              << " keyframes\nqdslam-view: open " << viewer.url() << " (Ctrl-C ends)" << std::endl;
    timespec wait{};
    const bool forever = duration <= 0;
    wait.tv_sec = static_cast<time_t>(duration);
    wait.tv_nsec = static_cast<long>((duration - static_cast<double>(wait.tv_sec)) * 1e9);
    for (;;) {
      const int sig = forever ? sigwaitinfo(&signals, nullptr) : sigtimedwait(&signals, nullptr, &wait);
      if (sig > 0 || (sig < 0 && errno == EAGAIN)) break;  // a signal, or --duration is over
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << e.what() << "\n";
    return 1;
  }
}
