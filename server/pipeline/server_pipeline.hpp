// The server's stage graph, on TBB:
//
//   capture thread ──drop-oldest queue──► feeder ─► decode (flow::function_node, decode_threads)
//     ─► sequencer_node (frame order) ─► tracking (serial function_node: SlamSystem::track)
//     ─► pose published at once;  local mapping runs inside SlamSystem (threaded mode, its own
//     bounded queue) ─► map snapshots ─► publishing lane (latest-wins) and the densifier
//     (background TBB work) ─► post-processing when exploration finishes ─► dense cloud published.
//
// Queue policies (DESIGN.md): camera → tracking drops the OLDEST frame when tracking falls behind
// (counted in the status as capture.dropped; a recording with `pace: fast` waits instead); tracking → mapping is
// SlamSystem's bounded queue; publishing is latest-wins per topic. Tracking never waits for mapping, densification or
// the network. Frames in the graph are bounded (decode_threads + 1 in flight), so the drop happens in the capture queue
// and nowhere else.
//
// The pipeline is also the ServerControl the command topic drives. With a finite source it runs
// to the end, finishes the exploration (final dense cloud published) and reports done().
#pragma once

#include <sys/types.h>

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "core/base/bounded_queue.hpp"
#include "core/pipeline/slam_system.hpp"
#include "server/commands.hpp"
#include "server/pipeline/latest_lane.hpp"
#include "server/pipeline/publish_sink.hpp"
#include "server/pipeline/stage_stats.hpp"
#include "server/server_config.hpp"
#include "server/sources/reconnecting_source.hpp"

namespace qdslam {
class PluginRegistry;
}

namespace qdslam::server {

class DenseStage;

// One tracked frame's cost, for benchmarks (ServerPipeline::on_frame_timing).
struct FrameTiming {
  std::uint64_t sequence = 0;  // the source's frame number
  double track_ms = 0.0;       // SlamSystem::track, wall clock (sequential mapping: with the mapping it triggers)
  double track_cpu_ms = 0.0;   // the same call, CPU time of the tracking thread
  double publish_pose_ms = 0.0;  // the pose hand-off to the sink (0 when no pose)
  bool pose = false;           // a pose was published
};

enum class RunOutcome {
  kRunning,
  kFinished,  // the source ended and the exploration was finished
  kStopped,   // request_stop()
  kFailed,    // the source failed for good or a stage threw; failure() says why
};

class ServerPipeline final : public ServerControl {
 public:
  // `source` is open; `camera` matches its frame size; `registry` may be null when
  // slam.densify.enabled is false. Throws ConfigError for unknown plugins.
  ServerPipeline(ServerConfig config, std::unique_ptr<ReconnectingSource> source, const CameraIntrinsics& camera,
                 PublishSink& sink, PluginRegistry* registry);
  ~ServerPipeline() override;  // request_stop() + join
  ServerPipeline(const ServerPipeline&) = delete;
  ServerPipeline& operator=(const ServerPipeline&) = delete;

  void start();
  // Graceful stop: capture stops, frames already captured are still tracked, local mapping
  // flushes; the run then ends with kStopped. Safe from any thread, idempotent.
  void request_stop();
  // Blocks until the run is over.
  RunOutcome wait();
  RunOutcome outcome() const;
  std::string failure() const;
  // Readable (eventfd) once the run is over: for poll() in main.
  int done_fd() const { return done_fd_; }

  // output.save_map_on_exit / save_cloud_on_exit, after the run. Returns what was written.
  std::vector<std::string> save_on_exit();
  // SIGHUP: applies the safe part of a re-read config (log level, densification plugins and
  // post-processing settings); returns a summary, including what needs a restart.
  std::string reload(const ServerConfig& config);
  transport::Status status() const;
  // Waits until published samples reached subscribers (see PublishSink::flush).
  bool flush_publishing(std::chrono::milliseconds timeout);

  // ServerControl (the command topic).
  std::string reset() override;
  std::string finish_exploration() override;
  std::string start_densification() override;
  std::string stop_densification() override;
  std::string save_map(const std::string& path) override;
  std::string save_cloud(const std::string& path) override;
  std::string set_matcher(const std::string& name) override;
  std::string set_denoiser(const std::string& name) override;
  std::string effective_config() const override;

  // Benchmarks: called on the tracking thread after every tracked frame. Set before start().
  void on_frame_timing(std::function<void(const FrameTiming&)> callback) { frame_timing_ = std::move(callback); }
  // SlamSystem's own per-frame tracking and per-keyframe mapping times (core/pipeline).
  StageTimings slam_timings() const;

  // Counters for tests and the final log line.
  std::uint64_t frames_captured() const { return capture_stats_.processed(); }
  std::uint64_t frames_dropped() const { return capture_queue_.dropped(); }
  std::uint64_t frames_tracked() const { return tracking_stats_.processed(); }
  std::uint64_t poses_published() const { return poses_published_; }

 private:
  struct Job;
  struct Prepared;
  struct Graph;

  void capture_loop();
  void feed_loop();
  void status_loop();
  Prepared decode(const Job& job);
  void track(const Prepared& p);
  void on_mapping_output(const MappingOutput& out, std::uint64_t generation);
  void publish_map(const MapSnapshotPtr& snapshot);
  void make_slam();  // slam_mutex_ held
  std::string finish_exploration_impl();
  std::string resolve_output_path(const std::string& path) const;
  void end_run(RunOutcome outcome, const std::string& why);

  mutable std::mutex config_mutex_;  // guards config_ (commands and SIGHUP change parts of it)
  ServerConfig config_;
  std::unique_ptr<ReconnectingSource> source_;
  CameraIntrinsics intrinsics_;
  PinholeCamera camera_;
  cv::Mat fov_mask_;
  PublishSink& sink_;
  std::unique_ptr<DenseStage> dense_;

  // Tracking owns the SLAM system; commands that need the map between frames take this lock.
  mutable std::mutex slam_mutex_;
  std::unique_ptr<SlamSystem> slam_;
  std::atomic<std::uint64_t> map_generation_{0};  // bumped by reset: late outputs of the old map are ignored

  BoundedQueue<CapturedFramePtr> capture_queue_;
  std::unique_ptr<Graph> graph_;
  mutable std::mutex flight_mutex_;
  std::condition_variable flight_cv_;
  int in_flight_ = 0;
  int max_in_flight_ = 2;

  std::unique_ptr<LatestWinsLane> lane_;  // publishing of map snapshots (latest-wins)
  StageStats capture_stats_{"capture"};
  StageStats decode_stats_{"preprocess"};
  StageStats tracking_stats_{"tracking"};
  StageStats pose_stats_{"publish_pose"};
  StageStats latency_stats_{"capture_to_pose"};
  StageStats postprocess_stats_{"postprocess"};
  std::atomic<std::uint64_t> poses_published_{0};
  std::function<void(const FrameTiming&)> frame_timing_;  // set before start(), then only read

  mutable std::mutex state_mutex_;  // guards the fields below
  std::string tracking_state_ = "NOT_INITIALIZED";
  std::string tracking_reason_;
  std::uint32_t keyframes_ = 0;
  std::uint64_t sparse_points_ = 0, dense_points_ = 0;
  bool exploration_finished_ = false;
  double last_stamp_ = 0.0;  // timestamp of the newest tracked frame
  double fps_ = 0.0;
  RunOutcome outcome_ = RunOutcome::kRunning;
  std::string failure_;
  bool source_ended_ = false;
  std::condition_variable done_cv_;

  std::mutex finish_mutex_;  // one finish_exploration at a time
  std::atomic<bool> stop_{false};
  std::atomic<bool> started_{false};
  std::mutex status_mutex_;
  std::condition_variable status_cv_;
  bool shutdown_ = false;  // guarded by status_mutex_: ends the status thread
  int done_fd_ = -1;
  std::thread capture_thread_, feed_thread_, status_thread_;
};

}  // namespace qdslam::server
