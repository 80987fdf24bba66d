// qdslam-record: records what a qdslam server publishes into a directory, as it arrives:
//   trajectory.tum        every camera pose (TUM: t tx ty tz qx qy qz qw), rewritten at most
//                         once a second and at the end (atomically: write + rename)
//   keyframes.tum         the latest keyframe path
//   dense_cloud_NNNN.ply  each dense cloud (or .pcd with --format pcd), sparse_map_NNNN.ply
// Files are written on a writer thread, never in a DDS callback. Runs until Ctrl-C, --duration
// or --max-clouds dense clouds. Exit 0 on a normal end, 1 on bad usage or a write error.
#include <atomic>
#include <deque>
#include <filesystem>
#include <iostream>

#include "clients/dds_cli.hpp"
#include "core/base/error.hpp"
#include "core/io/pcd.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "transport/hugepage_malloc.hpp"

using namespace qdslam;
namespace fs = std::filesystem;

namespace {

// Clouds waiting for the writer; beyond this the oldest is dropped (and counted) rather than
// letting a slow disk grow memory without bound.
constexpr std::size_t kMaxPendingClouds = 4;

struct PendingCloud {
  std::string name;  // dense_cloud_0001.ply
  PointCloud cloud;
};

class Recorder {
 public:
  Recorder(fs::path dir, bool pcd) : dir_(std::move(dir)), pcd_(pcd) {
    thread_ = std::thread([this] { run(); });
  }
  ~Recorder() { finish(); }

  void add_pose(const StampedPose& p) {
    std::lock_guard lock(mutex_);
    trajectory_.push_back(p);
    trajectory_dirty_ = true;
    wake_.notify_one();
  }
  void set_keyframes(const Trajectory& k) {
    std::lock_guard lock(mutex_);
    keyframes_ = k;
    keyframes_dirty_ = true;
    wake_.notify_one();
  }
  void add_cloud(const std::string& topic, const PointCloud& cloud) {
    std::lock_guard lock(mutex_);
    const int n = ++cloud_counts_[topic == "dense_cloud" ? 0 : 1];
    char name[64];
    std::snprintf(name, sizeof name, "%s_%04d.%s", topic.c_str(), n, pcd_ ? "pcd" : "ply");
    if (clouds_.size() >= kMaxPendingClouds) {
      std::cerr << "qdslam-record: disk too slow, dropped " << clouds_.front().name << "\n";
      clouds_.pop_front();
    }
    clouds_.push_back({name, cloud});
    wake_.notify_one();
  }
  // Writes what is pending, then stops the writer. Returns false if any write failed.
  bool finish() {
    {
      std::lock_guard lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_one();
    if (thread_.joinable()) thread_.join();
    return !failed_;
  }
  int dense_clouds() const {
    std::lock_guard lock(mutex_);
    return cloud_counts_[0];
  }
  std::size_t poses() const {
    std::lock_guard lock(mutex_);
    return trajectory_.size();
  }

 private:
  void run() {
    using Clock = std::chrono::steady_clock;
    auto next_flush = Clock::now();
    std::unique_lock lock(mutex_);
    for (;;) {
      wake_.wait_until(lock, trajectory_dirty_ ? next_flush : Clock::now() + std::chrono::hours(1), [&] {
        return stopping_ || !clouds_.empty() || keyframes_dirty_ || (trajectory_dirty_ && Clock::now() >= next_flush);
      });
      const bool last = stopping_ && clouds_.empty();
      std::deque<PendingCloud> clouds;
      clouds.swap(clouds_);
      std::optional<Trajectory> trajectory, keyframes;
      if (trajectory_dirty_ && (last || Clock::now() >= next_flush)) {
        trajectory = trajectory_;
        trajectory_dirty_ = false;
        next_flush = Clock::now() + std::chrono::seconds(1);
      }
      if (keyframes_dirty_) {
        keyframes = keyframes_;
        keyframes_dirty_ = false;
      }
      lock.unlock();
      for (const auto& c : clouds) write("cloud", dir_ / c.name, [&](const std::string& p) {
        if (pcd_) write_pcd(p, c.cloud);
        else write_ply(p, c.cloud);
        std::cerr << "qdslam-record: " << c.name << " (" << c.cloud.size() << " points)\n";
      });
      if (trajectory) write("trajectory", dir_ / "trajectory.tum", [&](const std::string& p) { write_tum(p, *trajectory); });
      if (keyframes) write("keyframes", dir_ / "keyframes.tum", [&](const std::string& p) { write_tum(p, *keyframes); });
      lock.lock();
      if (last && !trajectory_dirty_ && !keyframes_dirty_ && clouds_.empty()) return;
    }
  }

  // Writes to a temporary name and renames, so a reader never sees half a file.
  template <class F>
  void write(const char* what, const fs::path& path, F&& writer) {
    const fs::path tmp = path.string() + ".part";
    try {
      writer(tmp.string());
      fs::rename(tmp, path);
    } catch (const std::exception& e) {
      std::cerr << "qdslam-record: writing the " << what << " failed: " << e.what() << "\n";
      failed_ = true;
    }
  }

  const fs::path dir_;
  const bool pcd_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  Trajectory trajectory_, keyframes_;
  bool trajectory_dirty_ = false, keyframes_dirty_ = false, stopping_ = false;
  std::deque<PendingCloud> clouds_;
  int cloud_counts_[2] = {0, 0};
  std::atomic<bool> failed_{false};
  std::thread thread_;
};

}  // namespace

int main(int argc, char** argv) {
  // Large clouds decode into huge pages (transport/hugepage_malloc.hpp).
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  CLI::App app{"qdslam-record: record poses (TUM), keyframes and clouds (PLY/PCD) from a qdslam server"};
  client::DdsCli dds;
  dds.add_to(app);
  std::string output, format = "ply";
  double duration_s = 0;
  int max_clouds = 0;
  app.add_option("--output,-o", output, "directory to write into (created if missing)")->required();
  app.add_option("--format", format, "cloud file format")->check(CLI::IsMember({"ply", "pcd"}));
  app.add_option("--duration", duration_s, "stop after this many seconds (0 = until Ctrl-C)")->check(CLI::NonNegativeNumber);
  app.add_option("--max-clouds", max_clouds, "stop after this many dense clouds (0 = no limit)")->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  client::StopSignal stop;
  try {
    std::error_code ec;
    fs::create_directories(output, ec);
    if (!fs::is_directory(output)) throw IoError("cannot create output directory '" + output + "'");
    Recorder recorder(output, format == "pcd");
    transport::SlamSubscriber sub(dds.options, "qdslam-record");
    sub.on_pose([&](const StampedPose& p) { recorder.add_pose(p); });
    sub.on_keyframes([&](double, const Trajectory& k) { recorder.set_keyframes(k); });
    sub.on_dense_cloud([&](double, const PointCloud& c) {
      recorder.add_cloud("dense_cloud", c);
      stop.notify();
    });
    sub.on_sparse_map([&](double, const PointCloud& c) { recorder.add_cloud("sparse_map", c); });
    std::cerr << "qdslam-record: recording into " << output << "\n";
    stop.wait_until(client::deadline_after(duration_s),
                    [&] { return max_clouds > 0 && recorder.dense_clouds() >= max_clouds; });
    sub.on_pose({});
    sub.on_keyframes({});
    sub.on_dense_cloud({});
    sub.on_sparse_map({});
    const bool ok = recorder.finish();
    std::cerr << "qdslam-record: " << recorder.poses() << " poses, " << recorder.dense_clouds() << " dense clouds\n";
    return ok ? 0 : 1;
  } catch (const Error& e) {
    std::cerr << "qdslam-record: " << e.what() << "\n";
    return 1;
  }
}
