// qdslam-bench-stall: does a stalled or crashed subscriber change tracking latency? Runs the real
// server pipeline (ServerPipeline: capture, decode, tracking, mapping, densification, publishing
// through SlamPublisher on loopback-only DDS) on a recorded synthetic sequence, in four cases:
//   none     no subscriber at all;
//   normal   a subscriber process taking every topic;
//   stalled  the same subscriber, stopped with SIGSTOP after --stall-at of the frames (it keeps its
//            DDS endpoints and shared-memory ports but never reads or acknowledges again);
//   killed   the same subscriber, killed with SIGKILL after --kill-at of the frames (its endpoints
//            stay matched until their lease expires).
// By default the recording is replayed at its frame rate with threaded mapping, as a camera and the
// deployed server run; `--pace fast --mapping sequential` makes every case track the same frames
// with the same work (then per-frame CPU times are also compared frame by frame). Rounds
// interleave the cases (rotated order) so that load drift on a shared host hits all of them alike.
// Per frame it records SlamSystem::track's wall time and the tracking thread's CPU time, core's
// tracker-only time, and the publish_pose hand-off. JSON on
// stdout (p50/p99 per case, relative change against `none` and `normal`, per-round spread as the
// noise floor), progress on stderr. Run it inside a private network namespace:
//   tests/transport/run_in_netns.sh build/.../server/bench/qdslam-bench-stall --sequence DIR
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <numeric>
#include <sstream>
#include <thread>

#include "core/base/log.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/dense/plugin_registry.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"
#include "server/server_config.hpp"
#include "server/transport_sink.hpp"
#include "transport/bench/child_process.hpp"
#include "transport/hugepage_malloc.hpp"
#include "transport/slam_topics.hpp"

using namespace std::chrono_literals;
using nlohmann::json;
using qdslam::transport::ChildProcess;

namespace {

const std::vector<std::string> kCases = {"none", "normal", "stalled", "killed"};

struct Options {
  std::string sequence;
  std::string config;  // base server config (optional); source/pipeline/transport/output are overridden
  int rounds = 5;
  int frames = 0;  // 0 = the whole sequence
  double stall_at = 0.1, kill_at = 0.3;
  int domain = 91;
  std::vector<std::string> cases = kCases;
  bool densify = true;
  std::string pace = "realtime";     // as a camera delivers frames
  std::string mapping = "threaded";  // as deployed
  double timeout_s = 300;
};

double process_cpu_ms() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  auto ms = [](const timeval& t) { return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_usec) * 1e-3; };
  return ms(u.ru_utime) + ms(u.ru_stime);
}

std::string self_exe() { return std::filesystem::read_symlink("/proc/self/exe").string(); }

// --- the subscriber process --------------------------------------------------------------------

// Takes every topic, prints "ready" once matched and its counts when SIGTERM comes.
int run_subscriber(const Options& o) {
  sigset_t term;
  sigemptyset(&term);
  sigaddset(&term, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &term, nullptr);  // DDS threads inherit it; sigwait below takes it
  qdslam::transport::DdsOptions d;
  d.domain_id = o.domain;
  d.topic_namespace = "bench_stall";
  d.loopback_only = true;
  std::atomic<std::uint64_t> poses{0}, keyframes{0}, sparse{0}, dense{0}, status{0};
  qdslam::transport::SlamSubscriber sub(d, "bench-stall-sub");
  sub.on_pose([&](const qdslam::StampedPose&) { ++poses; });
  sub.on_keyframes([&](double, const qdslam::Trajectory&) { ++keyframes; });
  sub.on_sparse_map([&](double, const qdslam::PointCloud&) { ++sparse; });
  sub.on_dense_cloud([&](double, const qdslam::PointCloud&) { ++dense; });
  sub.on_status([&](const qdslam::transport::Status&) { ++status; });
  if (!sub.wait_for_server(std::chrono::milliseconds(static_cast<int>(o.timeout_s * 1000)))) return 1;
  std::cout << "ready" << std::endl;
  int sig = 0;
  sigwait(&term, &sig);
  std::cout << "received " << poses << " " << keyframes << " " << sparse << " " << dense << " " << status << std::endl;
  return 0;
}

// --- one run of the pipeline --------------------------------------------------------------------

struct RunResult {
  std::string case_name;
  int round = 0;
  std::vector<qdslam::server::FrameTiming> frames;
  std::vector<double> tracker_ms;  // core's Tracker::process per frame
  double process_cpu_ms = 0.0;     // the whole process (all pipeline and DDS threads) during the run
  double wall_s = 0.0;
  std::uint64_t poses_published = 0, frames_dropped = 0, keyframes = 0;
  std::string subscriber;  // what the subscriber reported (normal case) or what happened to it
};

qdslam::server::ServerConfig run_config(const Options& o) {
  qdslam::server::ServerConfig c;
  if (!o.config.empty()) c = qdslam::server::load_server_config(o.config);
  c.source.kind = "dataset";
  c.source.path = o.sequence;
  c.source.pace = o.pace;
  c.source.max_frames = o.frames;
  c.pipeline.mapping = o.mapping;
  c.transport.domain_id = o.domain;
  c.transport.topic_namespace = "bench_stall";
  c.transport.loopback_only = true;
  c.transport.profile_file.clear();
  c.transport.profile.clear();
  c.transport.wait_for_subscribers = 0;
  c.output.save_map_on_exit = c.output.save_cloud_on_exit = false;
  if (!o.densify) c.slam.densify.enabled = false;
  c.check();
  return c;
}

RunResult run_once(const Options& o, const std::string& case_name, int round, int total_frames) {
  using namespace qdslam::server;
  RunResult r;
  r.case_name = case_name;
  r.round = round;
  const ServerConfig config = run_config(o);
  qdslam::PluginRegistry& registry = qdslam::PluginRegistry::instance();
  check_config(config, registry);
  OpenedSource opened = open_source(config);

  qdslam::transport::SlamPublisher publisher(dds_options(config.transport));
  TransportSink sink(publisher);
  std::unique_ptr<ChildProcess> child;
  if (case_name != "none") {
    child = std::make_unique<ChildProcess>(std::vector<std::string>{
        self_exe(), "--role", "subscriber", "--domain", std::to_string(o.domain), "--timeout", std::to_string(o.timeout_s)});
    const auto line = child->read_line(60s);
    if (line != std::optional<std::string>("ready")) throw qdslam::Error("the subscriber process did not become ready");
    if (!publisher.wait_for_subscribers(1, 30s)) throw qdslam::Error("the subscriber never matched");
  }

  ServerPipeline pipeline(config, std::move(opened.source), opened.intrinsics, sink, &registry);
  const int stall_frame = std::max(1, static_cast<int>(std::lround(o.stall_at * total_frames)));
  const int kill_frame = std::max(1, static_cast<int>(std::lround(o.kill_at * total_frames)));
  const pid_t child_pid = child ? child->pid() : -1;
  r.frames.reserve(static_cast<std::size_t>(total_frames) + 16);
  // Runs on the tracking thread after each frame's measurements are taken: the signal is sent
  // between frames, and the latency of every later frame shows its effect.
  pipeline.on_frame_timing([&r, &case_name, stall_frame, kill_frame, child_pid](const FrameTiming& t) {
    r.frames.push_back(t);
    const auto n = static_cast<int>(r.frames.size());
    if (case_name == "stalled" && n == stall_frame) ::kill(child_pid, SIGSTOP);
    if (case_name == "killed" && n == kill_frame) ::kill(child_pid, SIGKILL);
  });
  const double cpu0 = process_cpu_ms();
  const auto t0 = std::chrono::steady_clock::now();
  pipeline.start();
  const RunOutcome outcome = pipeline.wait();
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.process_cpu_ms = process_cpu_ms() - cpu0;
  if (outcome == RunOutcome::kFailed) throw qdslam::Error("the pipeline failed: " + pipeline.failure());
  r.tracker_ms = pipeline.slam_timings().tracking_ms;
  r.poses_published = pipeline.poses_published();
  r.frames_dropped = pipeline.frames_dropped();
  r.keyframes = pipeline.status().keyframes;

  if (case_name == "normal") {
    // What a healthy subscriber got, once the last samples were acknowledged.
    publisher.wait_for_acknowledgments(5s);
    child->send_signal(SIGTERM);
    r.subscriber = child->read_line(10s).value_or("no report");
    child->wait(10s);
  } else if (case_name == "stalled") {
    r.subscriber = "stopped (SIGSTOP) after frame " + std::to_string(stall_frame);
  } else if (case_name == "killed") {
    r.subscriber = "killed (SIGKILL) after frame " + std::to_string(kill_frame);
    child->wait(10s);
  }
  return r;  // a stalled child is killed and reaped by ~ChildProcess
}

// --- statistics ----------------------------------------------------------------------------------

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const auto rank = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::clamp<std::size_t>(rank, 1, v.size()) - 1];
}

double mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

json summary(const std::vector<double>& v) {
  return {{"count", v.size()}, {"p50", quantile(v, 0.5)}, {"p90", quantile(v, 0.9)}, {"p99", quantile(v, 0.99)},
          {"max", quantile(v, 1.0)}, {"mean", mean(v)}};
}

double rel_change(double value, double base) { return base > 0.0 ? 100.0 * (value - base) / base : 0.0; }

struct MetricDef {
  const char* name;
  std::function<std::vector<double>(const RunResult&)> values;
};

std::vector<MetricDef> metrics() {
  auto from_frames = [](double qdslam::server::FrameTiming::*field, bool poses_only) {
    return [field, poses_only](const RunResult& r) {
      std::vector<double> v;
      for (const auto& f : r.frames)
        if (!poses_only || f.pose) v.push_back(f.*field);
      return v;
    };
  };
  return {
      {"track_ms", from_frames(&qdslam::server::FrameTiming::track_ms, false)},
      {"track_cpu_ms", from_frames(&qdslam::server::FrameTiming::track_cpu_ms, false)},
      {"tracker_only_ms", [](const RunResult& r) { return r.tracker_ms; }},
      {"publish_pose_ms", from_frames(&qdslam::server::FrameTiming::publish_pose_ms, true)},
  };
}

json analyse(const Options& o, const std::vector<RunResult>& runs) {
  json out;
  std::map<std::string, std::map<std::string, std::vector<double>>> pooled;  // case -> metric -> samples
  std::map<std::string, std::map<std::string, std::vector<double>>> round_p50, round_p99;
  std::map<std::string, std::vector<double>> cpu_per_frame;
  // Paired by frame: with sequential mapping the work of frame i is the same in every case, so the
  // median over rounds of frame i's CPU time is compared across cases.
  std::map<std::string, std::map<std::uint64_t, std::vector<double>>> cpu_by_frame;
  for (const auto& r : runs) {
    for (const auto& m : metrics()) {
      const auto v = m.values(r);
      auto& p = pooled[r.case_name][m.name];
      p.insert(p.end(), v.begin(), v.end());
      round_p50[r.case_name][m.name].push_back(quantile(v, 0.5));
      round_p99[r.case_name][m.name].push_back(quantile(v, 0.99));
    }
    cpu_per_frame[r.case_name].push_back(r.process_cpu_ms / std::max<std::size_t>(1, r.frames.size()));
    for (const auto& f : r.frames) cpu_by_frame[r.case_name][f.sequence].push_back(f.track_cpu_ms);
  }
  json cases = json::object();
  for (const auto& c : o.cases) {
    json j;
    for (const auto& m : metrics()) {
      j[m.name] = summary(pooled[c][m.name]);
      j[m.name]["per_round_p50"] = round_p50[c][m.name];
      j[m.name]["per_round_p99"] = round_p99[c][m.name];
    }
    j["process_cpu_ms_per_frame"] = {{"per_round", cpu_per_frame[c]}, {"median", quantile(cpu_per_frame[c], 0.5)}};
    json rj = json::array();
    for (const auto& r : runs) {
      if (r.case_name != c) continue;
      rj.push_back({{"round", r.round}, {"frames", r.frames.size()}, {"poses_published", r.poses_published},
                    {"frames_dropped", r.frames_dropped}, {"keyframes", r.keyframes}, {"wall_s", r.wall_s},
                    {"subscriber", r.subscriber}});
    }
    j["runs"] = rj;
    cases[c] = j;
  }
  out["cases"] = cases;

  // Relative change of p50 / p99 against each baseline that was run.
  json change = json::object();
  for (const std::string base : {"none", "normal"}) {
    if (!pooled.count(base)) continue;
    for (const auto& c : o.cases) {
      if (c == base) continue;
      json j;
      for (const auto& m : metrics()) {
        const auto& b = pooled[base][m.name];
        const auto& v = pooled[c][m.name];
        j[m.name] = {{"p50_percent", rel_change(quantile(v, 0.5), quantile(b, 0.5))},
                     {"p99_percent", rel_change(quantile(v, 0.99), quantile(b, 0.99))}};
      }
      // Paired per-frame CPU: sum over frames of the per-frame medians (mean change), and the
      // median of the per-frame ratios (typical frame).
      double sum_base = 0, sum_case = 0;
      std::vector<double> ratios;
      for (const auto& [seq, bv] : cpu_by_frame[base]) {
        const auto it = cpu_by_frame[c].find(seq);
        if (it == cpu_by_frame[c].end()) continue;
        const double mb = quantile(bv, 0.5), mc = quantile(it->second, 0.5);
        sum_base += mb;
        sum_case += mc;
        if (mb > 0) ratios.push_back(mc / mb);
      }
      if (o.mapping == "sequential") {  // only then is frame i the same work in every case
        j["track_cpu_paired_by_frame"] = {{"total_percent", rel_change(sum_case, sum_base)},
                                          {"median_frame_percent", 100.0 * (quantile(ratios, 0.5) - 1.0)},
                                          {"frames", ratios.size()}};
      }
      j["process_cpu_per_frame_percent"] =
          rel_change(quantile(cpu_per_frame[c], 0.5), quantile(cpu_per_frame[base], 0.5));
      change[c + "_vs_" + base] = j;
    }
  }
  out["relative_change"] = change;

  // Noise floor: how far apart the rounds of one case are (max - min of the per-round p50 and p99,
  // relative to their median). A change smaller than this cannot be told from load.
  json noise = json::object();
  for (const auto& c : o.cases) {
    json j;
    for (const auto& m : metrics()) {
      auto spread = [](const std::vector<double>& v) {
        if (v.empty()) return 0.0;
        const double med = quantile(v, 0.5);
        return med > 0 ? 100.0 * (*std::max_element(v.begin(), v.end()) - *std::min_element(v.begin(), v.end())) / med
                       : 0.0;
      };
      j[m.name] = {{"p50_spread_percent", spread(round_p50[c][m.name])},
                   {"p99_spread_percent", spread(round_p99[c][m.name])}};
    }
    noise[c] = j;
  }
  out["round_to_round_spread"] = noise;
  return out;
}

std::vector<std::string> split_cases(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string c; std::getline(in, c, ',');) {
    if (std::find(kCases.begin(), kCases.end(), c) == kCases.end())
      throw qdslam::ConfigError("--cases: '" + c + "' is not a case (allowed: none, normal, stalled, killed)");
    out.push_back(c);
  }
  if (out.empty()) throw qdslam::ConfigError("--cases: empty (allowed: none, normal, stalled, killed)");
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  // As the server does (transport/hugepage_malloc.hpp).
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  qdslam::keep_freed_memory_for_reuse();
  CLI::App app{
      "qdslam-bench-stall: tracking latency of the server pipeline with no subscriber, a normal one, a stalled "
      "(SIGSTOP) one and a killed (SIGKILL) one; loopback-only DDS, JSON on stdout. Run inside "
      "tests/transport/run_in_netns.sh."};
  Options o;
  std::string role, cases = "none,normal,stalled,killed";
  app.add_option("--sequence", o.sequence, "synthetic sequence folder (qdslam-synth output)");
  app.add_option("--config", o.config, "base server config (source, pipeline, transport and exit saves are overridden)");
  app.add_option("--rounds", o.rounds, "rounds; each runs every case once, in rotated order")->check(CLI::Range(1, 1000));
  app.add_option("--frames", o.frames, "frames per run (0 = the whole sequence)")->check(CLI::Range(0, 1000000));
  app.add_option("--stall-at", o.stall_at, "fraction of the frames after which the subscriber is stopped")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--kill-at", o.kill_at, "fraction of the frames after which the subscriber is killed")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--cases", cases, "comma-separated subset of none,normal,stalled,killed");
  app.add_option("--domain", o.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--pace", o.pace, "realtime: frames at their recorded rate, as a camera (default); fast: as fast as "
                 "tracking goes")->check(CLI::IsMember({"realtime", "fast"}));
  app.add_option("--mapping", o.mapping, "threaded: as deployed (default); sequential (needs --pace fast): every "
                 "case does the same work, frame for frame")->check(CLI::IsMember({"threaded", "sequential"}));
  app.add_flag("!--no-densify", o.densify, "turn densification off (shorter runs; tracking and publishing only)");
  app.add_option("--timeout", o.timeout_s, "seconds any single wait may take")->check(CLI::PositiveNumber);
  app.add_option("--role", role, "internal: run as the subscriber process")->check(CLI::IsMember({"subscriber"}));
  CLI11_PARSE(app, argc, argv);
  try {
    if (role == "subscriber") return run_subscriber(o);
    if (o.sequence.empty()) throw qdslam::ConfigError("--sequence is required (a qdslam-synth output folder)");
    o.cases = split_cases(cases);
    qdslam::set_log_level("warn");
    // How many frames a run tracks (for the stall / kill points).
    int total = o.frames;
    {
      const auto c = run_config(o);
      // Read once to the end (also puts the images in the page cache before the first run).
      auto opened = qdslam::server::open_source(c);
      int n = 0;
      for (;;) {
        const auto r = opened.source->next(10s);
        if (r.status == qdslam::server::CaptureSource::Status::kEnd) break;
        if (r.status == qdslam::server::CaptureSource::Status::kFrame) ++n;
      }
      opened.source->close();
      total = n;
    }
    if (total <= 0) throw qdslam::Error("the sequence '" + o.sequence + "' has no frames");

    json out;
    out["host_cores"] = sysconf(_SC_NPROCESSORS_ONLN);
    double load[3] = {0, 0, 0};
    if (getloadavg(load, 3) == 3) out["load_average_at_start"] = {load[0], load[1], load[2]};
    out["sequence"] = o.sequence;
    out["malloc_hugepages"] = qdslam::transport::hugepage_malloc_enabled();
    out["frames_per_run"] = total;
    out["rounds"] = o.rounds;
    out["densify"] = o.densify;
    out["pace"] = o.pace;
    out["mapping"] = o.mapping;
    out["stall_at_frame"] = std::lround(o.stall_at * total);
    out["kill_at_frame"] = std::lround(o.kill_at * total);
    std::vector<RunResult> runs;
    for (int round = 0; round < o.rounds; ++round) {
      for (std::size_t k = 0; k < o.cases.size(); ++k) {
        const std::string& c = o.cases[(k + static_cast<std::size_t>(round)) % o.cases.size()];
        std::cerr << "bench-stall: round " << round + 1 << "/" << o.rounds << ", case " << c << " ..." << std::flush;
        runs.push_back(run_once(o, c, round, total));
        const auto& r = runs.back();
        std::vector<double> t;
        for (const auto& f : r.frames) t.push_back(f.track_ms);
        std::cerr << " " << r.frames.size() << " frames in " << r.wall_s << " s, track p50 " << quantile(t, 0.5)
                  << " ms p99 " << quantile(t, 0.99) << " ms" << (r.subscriber.empty() ? "" : "; subscriber: ")
                  << r.subscriber << "\n";
      }
    }
    if (getloadavg(load, 3) == 3) out["load_average_at_end"] = {load[0], load[1], load[2]};
    out.update(analyse(o, runs));
    std::cout << out.dump(2) << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "\nqdslam-bench-stall: " << e.what() << "\n";
    return 1;
  }
}
