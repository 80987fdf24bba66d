// qdslam-record: records what a qdslam server publishes into a directory, as it arrives:
//   trajectory.tum        every camera pose (TUM: t tx ty tz qx qy qz qw), rewritten at most
//                         once a second and at the end (atomically: write + rename)
//   keyframes.tum         the latest keyframe path
//   dense_cloud_NNNN.ply  each dense cloud (or .pcd with --format pcd), sparse_map_NNNN.ply
// With --mcap FILE, everything (poses, /tf, keyframe path, both clouds, status) also goes into one
// MCAP file of ROS 2 messages (core/io/mcap_recording.hpp) that ros2 bag, Foxglove and Lichtblick
// open; --output is then optional. Files are written on writer threads, never in a DDS callback.
// Runs until Ctrl-C, --duration, --max-clouds dense clouds (the growing clouds of the sweep count)
// or, with --until-final, the exploration's final cloud. Exit 0 on a normal end, 1 on bad usage or
// a write error.
#include <atomic>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <iostream>
#include <optional>

#include "clients/dds_cli.hpp"
#include "core/base/error.hpp"
#include "core/base/stage.hpp"
#include "core/io/mcap_recording.hpp"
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

// The MCAP file, written by a stage of its own: the DDS callbacks post, the stage's thread writes.
// Its lane drops the oldest message beyond kMcapBacklog (a disk that cannot keep up loses
// messages, counted, rather than growing memory without bound).
class McapSink {
 public:
  static constexpr std::size_t kMcapBacklog = 4096;
  using Event = std::function<void(McapRecording&)>;

  McapSink(const std::string& path, const std::string& ns)
      : recording_(path, ns),
        stage_({"mcap", LanePolicy::kDropOldest, kMcapBacklog, RunMode::kThreaded}, [this](Event& e) { write(e); }) {}

  void post(Event e) { stage_.post(std::move(e)); }
  // Writes what waits and the file's summary; false if a write failed.
  bool finish() {
    stage_.stop();
    try {
      recording_.close();
    } catch (const Error& e) {
      std::cerr << "qdslam-record: " << e.what() << "\n";
      failed_ = true;
    }
    if (stage_.replaced() > 0)
      std::cerr << "qdslam-record: the disk was too slow for " << recording_.path() << ": " << stage_.replaced()
                << " messages dropped\n";
    return !failed_;
  }
  std::uint64_t messages() const { return recording_.messages(); }

 private:
  void write(Event& e) {
    if (failed_) return;
    try {
      e(recording_);
    } catch (const Error& err) {
      std::cerr << "qdslam-record: writing " << recording_.path() << " failed: " << err.what() << "\n";
      failed_ = true;
    }
  }

  McapRecording recording_;
  bool failed_ = false;  // set and read on the stage's thread, read after stop()
  Stage<Event> stage_;   // last: its thread stops before the recording goes
};

ros2::StatusFields status_fields(const transport::Status& s) {
  ros2::StatusFields f;
  f.stamp = s.stamp;
  f.frame = McapRecording::kWorldFrame;
  f.tracking_state = s.tracking_state;
  f.tracking_reason = s.tracking_reason;
  f.fps = s.fps;
  for (const auto& st : s.stages)
    f.stages.push_back({st.name, st.latency_p50_ms, st.latency_p99_ms, st.queue_depth, st.queue_capacity, st.processed,
                        st.dropped, st.cpu_s});
  f.keyframes = s.keyframes;
  f.sparse_points = s.sparse_points;
  f.dense_points = s.dense_points;
  f.source_state = s.source_state;
  f.source_message = s.source_message;
  f.exploration_finished = s.exploration_finished;
  f.dense_agreement = s.dense_agreement;
  f.dense_median_relative = s.dense_median_relative;
  f.dense_coverage = s.dense_coverage;
  f.map_id = s.map_id;
  f.maps = s.maps;
  f.maps_in_atlas = s.maps_in_atlas;
  f.maps_merged = s.maps_merged;
  f.loops_closed = s.loops_closed;
  return f;
}

}  // namespace

int main(int argc, char** argv) {
  // Large clouds decode into huge pages (transport/hugepage_malloc.hpp).
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  CLI::App app{"qdslam-record: record poses (TUM), keyframes and clouds (PLY/PCD) from a qdslam server"};
  client::DdsCli dds;
  dds.add_to(app);
  std::string output, format = "ply", mcap;
  double duration_s = 0;
  int max_clouds = 0;
  bool until_final = false;
  app.add_option("--output,-o", output, "directory to write TUM and PLY/PCD files into (created if missing)");
  app.add_option("--mcap", mcap,
                 "also (or only) write one MCAP file of ROS 2 messages: poses, /tf, keyframe path, sparse and dense "
                 "clouds, status (for ros2 bag, Foxglove, Lichtblick)");
  app.add_option("--format", format, "cloud file format")->check(CLI::IsMember({"ply", "pcd"}));
  app.add_option("--duration", duration_s, "stop after this many seconds (0 = until Ctrl-C)")->check(CLI::NonNegativeNumber);
  app.add_option(
         "--max-clouds", max_clouds,
         "stop after this many dense clouds, the growing clouds published while exploring included (0 = no limit)")
      ->check(CLI::NonNegativeNumber);
  app.add_flag("--until-final", until_final,
               "stop once the exploration's final dense cloud is in (the status says finished, of that cloud's size)");
  CLI11_PARSE(app, argc, argv);
  if (output.empty() && mcap.empty()) {
    std::cerr << "qdslam-record: give --output DIR, --mcap FILE or both\n";
    return 1;
  }

  client::StopSignal stop;
  try {
    std::optional<Recorder> recorder;
    if (!output.empty()) {
      std::error_code ec;
      fs::create_directories(output, ec);
      if (!fs::is_directory(output)) throw IoError("cannot create output directory '" + output + "'");
      recorder.emplace(output, format == "pcd");
    }
    std::optional<McapSink> sink;
    if (!mcap.empty()) sink.emplace(mcap, dds.options.topic_namespace);
    transport::SlamSubscriber sub(dds.options, "qdslam-record");
    std::atomic<int> dense_clouds{0};
    std::atomic<std::size_t> poses{0};
    // --until-final: the size of the last dense cloud and of the finished status' cloud (the final
    // cloud and the finished status may arrive in either order).
    std::atomic<std::uint64_t> last_cloud{0}, finished_points{0};
    std::atomic<bool> final_in{false};
    auto check_final = [&] {
      const std::uint64_t f = finished_points.load();
      if (f > 0 && last_cloud.load() == f) final_in = true;
    };
    sub.on_pose([&](const StampedPose& p) {
      ++poses;
      if (recorder) recorder->add_pose(p);
      if (sink) sink->post([p](McapRecording& r) { r.pose(p.timestamp, p.T_w_c); });
    });
    sub.on_keyframes([&](double t, const Trajectory& k) {
      if (recorder) recorder->set_keyframes(k);
      if (sink) sink->post([t, k](McapRecording& r) { r.keyframes(t, k); });
    });
    sub.on_dense_cloud([&](double t, const PointCloud& c) {
      ++dense_clouds;
      last_cloud = c.size();
      check_final();
      if (recorder) recorder->add_cloud("dense_cloud", c);
      if (sink) sink->post([t, c](McapRecording& r) { r.dense_cloud(t, c); });
      stop.notify();
    });
    sub.on_sparse_map([&](double t, const PointCloud& c) {
      if (recorder) recorder->add_cloud("sparse_map", c);
      if (sink) sink->post([t, c](McapRecording& r) { r.sparse_map(t, c); });
    });
    sub.on_status([&](const transport::Status& s) {
      if (sink) sink->post([f = status_fields(s)](McapRecording& r) { r.status(f); });
      finished_points = s.exploration_finished ? s.dense_points : 0;
      check_final();
      if (final_in) stop.notify();
    });
    std::cerr << "qdslam-record: recording into " << (output.empty() ? mcap : output)
              << (!output.empty() && !mcap.empty() ? " and " + mcap : "") << "\n";
    stop.wait_until(client::deadline_after(duration_s), [&] {
      return (max_clouds > 0 && dense_clouds.load() >= max_clouds) || (until_final && final_in.load());
    });
    sub.on_pose({});
    sub.on_keyframes({});
    sub.on_dense_cloud({});
    sub.on_sparse_map({});
    sub.on_status({});
    bool ok = true;
    if (recorder) ok = recorder->finish() && ok;
    if (sink) ok = sink->finish() && ok;
    std::cerr << "qdslam-record: " << poses.load() << " poses, " << dense_clouds.load() << " dense clouds";
    if (sink) std::cerr << "; " << sink->messages() << " messages in " << mcap;
    std::cerr << "\n";
    return ok ? 0 : 1;
  } catch (const Error& e) {
    std::cerr << "qdslam-record: " << e.what() << "\n";
    return 1;
  }
}
