// qdslam-bench-dds: DDS latency and throughput of qdslam's transport, publisher and subscribers
// in separate processes on this host (the subscribers are this program re-executed with
// --role, or qdslam-cyclone-sub), loopback only. Prints one JSON document on stdout:
//   * pose latency, publish_pose() -> SlamSubscriber::on_pose() in another process (Fast DDS,
//     shared memory): p50 / p99 / max over --poses poses sent at --pose-rate Hz;
//   * 1M-point PointCloud2 delivery, publish_dense_cloud() -> on_dense_cloud() (decoded
//     PointCloud in hand) in another process (Fast DDS, shared memory), first and later samples;
//   * the same cloud to a CycloneDDS subscriber process (UDP loopback: Cyclone has no shared
//     memory with Fast DDS), time until the Cyclone reader has the PointCloud2 sample.
// Send times travel in the message stamps as CLOCK_MONOTONIC seconds (one clock per host).
// Run it inside a network namespace so nothing can leave the host:
//   tests/transport/run_in_netns.sh build/.../qdslam-bench-dds
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <thread>
#include <cstdlib>
#include <condition_variable>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <sstream>

#include "core/base/error.hpp"
#include "transport/bench/child_process.hpp"
#include "transport/hugepage_malloc.hpp"
#include "transport/slam_topics.hpp"

using namespace std::chrono_literals;
using qdslam::transport::ChildProcess;
using qdslam::transport::DdsOptions;
using qdslam::transport::SlamPublisher;
using qdslam::transport::SlamSubscriber;
using nlohmann::json;

namespace {

std::int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}
double monotonic_s() { return static_cast<double>(monotonic_ns()) * 1e-9; }
std::int64_t stamp_to_ns(double s) { return static_cast<std::int64_t>(std::llround(s * 1e9)); }

// CPU time (user + system, all threads) this process used so far, in ms.
double process_cpu_ms() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  auto ms = [](const timeval& t) { return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_usec) * 1e-3; };
  return ms(u.ru_utime) + ms(u.ru_stime);
}

struct Options {
  int domain = 77;
  int poses = 2000;
  double pose_rate = 100.0;
  std::size_t cloud_points = 1'000'000;
  int clouds = 5;
  bool dense_fields = false;  // x y z rgb (16 B/point) or + normals + confidence (32 B/point)
  bool cyclone = true;
  std::string cyclone_sub;
  double timeout_s = 60;
  double cloud_rate_limit_mbps = 0;
};

DdsOptions dds_options(const Options& o) {
  DdsOptions d;
  d.domain_id = o.domain;
  d.topic_namespace = "qdslam_bench";
  d.loopback_only = true;
  d.cloud_rate_limit_mbps = o.cloud_rate_limit_mbps;
  return d;
}

qdslam::PointCloud make_cloud(std::size_t n, bool dense_fields) {
  qdslam::PointCloud c;
  c.points.resize(n);
  c.colors.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c.points[i] = {0.01f * f, std::sin(0.001f * f), 60.0f + 0.0001f * f};
    c.colors[i] = {static_cast<std::uint8_t>(i), static_cast<std::uint8_t>(i >> 8), 128};
  }
  if (dense_fields) {
    c.normals.assign(n, Eigen::Vector3f(0.0f, 0.0f, -1.0f));
    c.scalars.push_back({"confidence", std::vector<float>(n, 0.75f)});
  }
  return c;
}

json percentiles_ms(std::vector<double> ms) {
  if (ms.empty()) return json::object();
  std::sort(ms.begin(), ms.end());
  auto at = [&](double q) {
    const std::size_t i = std::min(ms.size() - 1, static_cast<std::size_t>(std::ceil(q * static_cast<double>(ms.size())) - 1));
    return ms[i];
  };
  return {{"count", ms.size()}, {"min_ms", ms.front()}, {"p50_ms", at(0.50)}, {"p90_ms", at(0.90)},
          {"p99_ms", at(0.99)}, {"max_ms", ms.back()}};
}

// --- child roles -------------------------------------------------------------------------------

// Prints "ready" once matched, then "pose <stamp_ns> <recv_ns>" / "cloud <stamp_ns> <recv_ns> <points>".
int run_child(const Options& o, const std::string& role) {
  // SIGTERM from the parent means "that was all": blocked here (DDS threads inherit the mask)
  // and taken by a sigwait thread that ends the wait below.
  sigset_t term;
  sigemptyset(&term);
  sigaddset(&term, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &term, nullptr);
  std::mutex m;
  std::condition_variable cv;
  bool stop = false;
  std::thread([&m, &cv, &stop, term] {
    int sig = 0;
    sigwait(&term, &sig);
    {
      std::lock_guard lock(m);
      stop = true;
    }
    cv.notify_all();
  }).detach();
  SlamSubscriber sub(dds_options(o), "bench-" + role);
  int poses = 0, clouds = 0;
  // Pose lines are kept and printed at the end: a callback blocked on a full stdout pipe would
  // stall the DDS thread and show up as latency.
  std::vector<std::pair<std::int64_t, std::int64_t>> pose_times;
  pose_times.reserve(static_cast<std::size_t>(std::max(0, o.poses)));
  const int want_poses = role == "pose-sub" ? o.poses : 0;
  const int want_clouds = role == "cloud-sub" ? o.clouds + 1 : 0;  // + the warm-up
  if (want_poses > 0) {
    sub.on_pose([&](const qdslam::StampedPose& p) {
      const std::int64_t now = monotonic_ns();
      std::lock_guard lock(m);
      pose_times.emplace_back(stamp_to_ns(p.timestamp), now);
      ++poses;
      cv.notify_all();
    });
  }
  if (want_clouds > 0) {
    sub.on_dense_cloud([&](double stamp, const qdslam::PointCloud& c) {
      const std::int64_t now = monotonic_ns();
      std::lock_guard lock(m);
      std::cout << "cloud " << stamp_to_ns(stamp) << " " << now << " " << c.size() << std::endl;
      ++clouds;
      cv.notify_all();
    });
  }
  if (!sub.wait_for_server(std::chrono::milliseconds(static_cast<int>(o.timeout_s * 1000)))) return 1;
  {
    std::lock_guard lock(m);
    std::cout << "ready" << std::endl;
  }
  std::unique_lock lock(m);
  const bool done = cv.wait_for(lock, std::chrono::milliseconds(static_cast<int>(o.timeout_s * 1000)),
                                [&] { return stop || (poses >= want_poses && clouds >= want_clouds); });
  for (const auto& [stamp, recv] : pose_times) std::cout << "pose " << stamp << " " << recv << "\n";
  std::cout << "cpu " << process_cpu_ms() << "\n";
  std::cout << std::flush;
  return done ? 0 : 1;
}

// --- publisher side ----------------------------------------------------------------------------

std::vector<std::string> words(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> w;
  for (std::string x; in >> x;) w.push_back(x);
  return w;
}

std::string self_exe() { return std::filesystem::read_symlink("/proc/self/exe").string(); }

std::vector<std::string> child_args(const Options& o, const std::string& role) {
  return {self_exe(), "--role", role, "--domain", std::to_string(o.domain), "--poses", std::to_string(o.poses),
          "--clouds", std::to_string(o.clouds), "--timeout", std::to_string(o.timeout_s)};
}

void expect_ready(ChildProcess& child, const std::string& what, double timeout_s) {
  const auto line = child.read_line(std::chrono::milliseconds(static_cast<int>(timeout_s * 1000)));
  if (line != std::optional<std::string>("ready")) throw qdslam::Error(what + " did not become ready");
}

json bench_poses(const Options& o, SlamPublisher& pub) {
  std::cerr << "bench: pose latency, " << o.poses << " poses at " << o.pose_rate << " Hz\n";
  ChildProcess child(child_args(o, "pose-sub"));
  expect_ready(child, "pose subscriber", o.timeout_s);
  if (!pub.wait_for_subscribers(1, 20s)) throw qdslam::Error("pose subscriber never matched");
  const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / o.pose_rate));
  std::mutex m;
  std::condition_variable never;
  auto next = std::chrono::steady_clock::now();
  std::vector<double> publish_call_us;
  for (int i = 0; i < o.poses; ++i) {
    qdslam::SE3d T = qdslam::SE3d::Identity();
    T.translation() = Eigen::Vector3d(0.001 * i, 0.0, 50.0);
    const auto t0 = std::chrono::steady_clock::now();
    pub.publish_pose({monotonic_s(), T});
    publish_call_us.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
    next += period;
    std::unique_lock lock(m);
    never.wait_until(lock, next, [] { return false; });  // pacing at the pose rate
  }
  pub.wait_for_acknowledgments(10s);
  // Poses replaced in the publisher's latest-wins mailbox (its thread was not scheduled before
  // the next pose came) never go out: count them instead of waiting for them. The child prints
  // its measurements when it has them all, or at SIGTERM after a short grace period.
  const auto replaced = pub.replaced_samples();
  child.send_signal(SIGTERM);
  std::vector<double> latency_ms;
  for (std::uint64_t i = 0; i + replaced < static_cast<std::uint64_t>(o.poses); ++i) {
    const auto line = child.read_line(i == 0 ? 5s : 2s);
    if (!line) break;
    const auto w = words(*line);
    if (w.size() == 3 && w[0] == "pose") latency_ms.push_back(static_cast<double>(std::stoll(w[2]) - std::stoll(w[1])) * 1e-6);
  }
  child.wait(10s);
  json j = percentiles_ms(latency_ms);
  j["sent"] = o.poses;
  j["replaced_in_mailbox"] = replaced;
  j["received"] = latency_ms.size();
  std::sort(publish_call_us.begin(), publish_call_us.end());
  j["publish_pose_call_us"] = {{"p50", publish_call_us[publish_call_us.size() / 2]},
                               {"max", publish_call_us.back()}};
  return j;
}

// Publishes warm-up + o.clouds clouds, each once the previous one was acknowledged.
void send_clouds(const Options& o, SlamPublisher& pub, const std::shared_ptr<const qdslam::PointCloud>& cloud) {
  auto warm = std::make_shared<qdslam::PointCloud>();
  warm->points = {Eigen::Vector3f::Zero()};
  pub.publish_dense_cloud(monotonic_s(), warm);
  if (!pub.wait_for_acknowledgments(20s)) throw qdslam::Error("warm-up cloud not acknowledged");
  for (int i = 0; i < o.clouds; ++i) {
    pub.publish_dense_cloud(monotonic_s(), cloud);
    if (!pub.wait_for_acknowledgments(std::chrono::milliseconds(static_cast<int>(o.timeout_s * 1000))))
      throw qdslam::Error("cloud " + std::to_string(i) + " not acknowledged in time");
    std::cerr << "bench:   cloud " << i + 1 << "/" << o.clouds << " acknowledged\n";
  }
}

json delivery_summary(const std::vector<double>& ms) {
  json j;
  if (ms.empty()) return j;
  j["first_ms"] = ms.front();
  j["all_ms"] = ms;
  std::vector<double> later(ms.begin() + 1, ms.end());
  if (!later.empty()) {
    std::sort(later.begin(), later.end());
    j["later_median_ms"] = later[later.size() / 2];
    j["later_max_ms"] = later.back();
  }
  return j;
}

json bench_fastdds_cloud(const Options& o, SlamPublisher& pub, const std::shared_ptr<const qdslam::PointCloud>& cloud) {
  std::cerr << "bench: " << cloud->size() << "-point cloud, Fast DDS subscriber process (SHM)\n";
  ChildProcess child(child_args(o, "cloud-sub"));
  expect_ready(child, "cloud subscriber", o.timeout_s);
  if (!pub.wait_for_subscribers(1, 20s)) throw qdslam::Error("cloud subscriber never matched");
  const double cpu0 = process_cpu_ms();
  send_clouds(o, pub, cloud);
  const double publisher_cpu = process_cpu_ms() - cpu0;
  std::vector<double> ms;
  double subscriber_cpu = -1;
  for (int i = 0; i < o.clouds + 2; ++i) {
    const auto line = child.read_line(std::chrono::milliseconds(static_cast<int>(o.timeout_s * 1000)));
    if (!line) break;
    const auto w = words(*line);
    if (w.size() == 4 && w[0] == "cloud" && std::stoull(w[3]) == cloud->size())
      ms.push_back(static_cast<double>(std::stoll(w[2]) - std::stoll(w[1])) * 1e-6);
    if (w.size() == 2 && w[0] == "cpu") subscriber_cpu = std::stod(w[1]);
  }
  child.wait(10s);
  json j = delivery_summary(ms);
  j["received"] = ms.size();
  // CPU per cloud, independent of how loaded the host is: the publisher's over the sends (its
  // pose/tf/status threads idle), the subscriber's over its whole life (discovery is small).
  j["publisher_cpu_ms_per_cloud"] = publisher_cpu / (o.clouds + 1);
  if (subscriber_cpu >= 0) j["subscriber_process_cpu_ms_per_cloud"] = subscriber_cpu / (o.clouds + 1);
  j["what"] = "publish_dense_cloud() -> on_dense_cloud() with the decoded PointCloud";
  return j;
}

json bench_cyclone_cloud(const Options& o, SlamPublisher& pub, const std::shared_ptr<const qdslam::PointCloud>& cloud) {
  std::cerr << "bench: " << cloud->size() << "-point cloud, CycloneDDS subscriber process (UDP loopback)\n";
  ChildProcess child({o.cyclone_sub, "--loopback", "--domain", std::to_string(o.domain), "--namespace", "qdslam_bench",
                      "--poses", "0", "--clouds", std::to_string(o.clouds + 1), "--timeout", std::to_string(o.timeout_s)});
  expect_ready(child, "Cyclone subscriber", o.timeout_s);
  if (!pub.wait_for_subscribers(1, 20s)) throw qdslam::Error("Cyclone subscriber never matched");
  send_clouds(o, pub, cloud);
  std::vector<double> ms;
  for (int i = 0; i < o.clouds + 1; ++i) {
    const auto line = child.read_line(std::chrono::milliseconds(static_cast<int>(o.timeout_s * 1000)));
    if (!line) break;
    const auto w = words(*line);
    if (w.size() == 11 && w[0] == "cloud" && std::stoull(w[4]) == cloud->size()) {
      const std::int64_t stamp = std::stoll(w[1]) * 1'000'000'000 + std::stoll(w[2]);
      ms.push_back(static_cast<double>(std::stoll(w[10]) - stamp) * 1e-6);
    }
  }
  child.wait(10s);
  json j = delivery_summary(ms);
  j["received"] = ms.size();
  j["what"] = "publish_dense_cloud() -> CycloneDDS dds_take() of the PointCloud2";
  return j;
}

std::string default_cyclone_sub() {
#ifdef QDSLAM_CYCLONE_SUB
  if (std::filesystem::exists(QDSLAM_CYCLONE_SUB)) return QDSLAM_CYCLONE_SUB;
#endif
  return (std::filesystem::path(self_exe()).parent_path() / "qdslam-cyclone-sub").string();
}

}  // namespace

int main(int argc, char** argv) {
  // The publisher and its subscriber processes (which inherit the setting) use huge pages for
  // malloc unless QDSLAM_MALLOC_HUGEPAGES=0 (transport/hugepage_malloc.hpp).
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  CLI::App app{"qdslam DDS benchmark: pose latency and 1M-point cloud delivery across processes (loopback only); "
               "JSON on stdout. Run inside tests/transport/run_in_netns.sh."};
  Options o;
  std::string role;
  app.add_option("--domain", o.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--poses", o.poses, "poses for the latency measurement")->check(CLI::PositiveNumber);
  app.add_option("--pose-rate", o.pose_rate, "pose rate in Hz")->check(CLI::Range(1.0, 5000.0));
  app.add_option("--cloud-points", o.cloud_points, "points per cloud")->check(CLI::PositiveNumber);
  app.add_option("--clouds", o.clouds, "clouds per subscriber (after one warm-up)")->check(CLI::PositiveNumber);
  app.add_flag("--dense-fields", o.dense_fields, "clouds with normals and confidence (32 B/point) instead of x y z rgb (16 B/point)");
  app.add_flag("!--no-cyclone", o.cyclone, "skip the CycloneDDS subscriber");
  app.add_option("--cyclone-sub", o.cyclone_sub, "path of qdslam-cyclone-sub");
  app.add_option("--timeout", o.timeout_s, "seconds any single wait may take")->check(CLI::PositiveNumber);
  app.add_option("--cloud-rate-limit-mbps", o.cloud_rate_limit_mbps,
                 "DdsOptions::cloud_rate_limit_mbps of the publisher (0 = no cap)")->check(CLI::Range(0.0, 100000.0));
  app.add_option("--role", role, "internal: run as a subscriber process")->check(CLI::IsMember({"pose-sub", "cloud-sub"}));
  CLI11_PARSE(app, argc, argv);
  try {
    if (!role.empty()) return run_child(o, role);
    if (o.cyclone_sub.empty()) o.cyclone_sub = default_cyclone_sub();
    if (o.cyclone && !std::filesystem::exists(o.cyclone_sub))
      throw qdslam::IoError("qdslam-cyclone-sub not found at '" + o.cyclone_sub + "' (pass --cyclone-sub or --no-cyclone)");

    json out;
    out["host_cores"] = sysconf(_SC_NPROCESSORS_ONLN);
    double load[3] = {0, 0, 0};
    if (getloadavg(load, 3) == 3) out["load_average_1_5_15"] = {load[0], load[1], load[2]};
    out["cloud_rate_limit_mbps"] = o.cloud_rate_limit_mbps;
    {
      const char* t = std::getenv("GLIBC_TUNABLES");
      out["malloc_hugepages"] = t != nullptr && std::string(t).find("glibc.malloc.hugetlb=1") != std::string::npos;
    }
    out["transport"] = "Fast DDS 2.9 loopback-only participants (SHM + UDPv4 127.0.0.1)";
    {
      SlamPublisher pub(dds_options(o));
      out["pose_latency"] = bench_poses(o, pub);
    }
    const auto cloud = std::make_shared<const qdslam::PointCloud>(make_cloud(o.cloud_points, o.dense_fields));
    out["cloud"] = {{"points", o.cloud_points}, {"bytes_per_point", o.dense_fields ? 32 : 16},
                    {"data_mb", static_cast<double>(o.cloud_points * (o.dense_fields ? 32 : 16)) / 1e6}};
    {
      SlamPublisher pub(dds_options(o));
      out["cloud_fastdds_shm"] = bench_fastdds_cloud(o, pub, cloud);
    }
    if (o.cyclone) {
      SlamPublisher pub(dds_options(o));
      out["cloud_cyclone_udp"] = bench_cyclone_cloud(o, pub, cloud);
    }
    std::cout << out.dump(2) << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "qdslam-bench-dds: " << e.what() << "\n";
    return 1;
  }
}
