// The server's pipeline: the wiring of its stages (docs/architecture.md draws it).
//
//   capture thread ─► capture lane (drop-oldest; blocking for `pace: fast`) ─► feeder
//     ─► decode (TBB flow::function_node, decode_threads in parallel) ─► sequencer_node (frame order)
//     ─► tracking (serial function_node: SlamSystem::track) ─► pose to the sink at once
//   SlamSystem ─► local_mapping Stage (blocking lane, urgent control messages) ─► map snapshots
//     ─► publish_map Stage (latest-wins) and the DenseController (densifier's background threads)
//   finish_exploration ─► post-processing ─► dense cloud to the sink
//
// Policies (core/base/lane.hpp): tracking never waits for mapping, densification or the network.
// Frames in the TBB graph are bounded (decode_threads + 1 in flight), so when tracking falls
// behind a live source the drop happens in the capture lane and nowhere else (counted in the
// status as capture.dropped). Every stage reports its StageStats on the status topic.
//
// The command topic, SIGHUP and the saves at exit go through ServerCommands (server_commands.hpp),
// which acts on the pipeline through the thread-safe methods below. With a finite source the
// pipeline runs to the end, finishes the exploration (final dense cloud published) and reports
// done().
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "core/base/lane.hpp"
#include "core/base/stage.hpp"
#include "core/base/stage_stats.hpp"
#include "core/dense/held_out.hpp"
#include "core/pipeline/slam_system.hpp"
#include "server/pipeline/publish_sink.hpp"
#include "server/server_config.hpp"
#include "server/sources/reconnecting_source.hpp"

namespace qdslam {
class PluginRegistry;
}

namespace qdslam::server {

class DenseController;

// One tracked frame's cost, for benchmarks (ServerPipeline::on_frame_timing).
struct FrameTiming {
  std::uint64_t sequence = 0;  // the source's frame number
  double track_ms = 0.0;       // SlamSystem::track, wall clock (sequential mapping: with the mapping it triggers)
  double track_cpu_ms = 0.0;   // the same call's CPU time (its parallel work on TBB's workers too)
  double publish_pose_ms = 0.0;  // the pose hand-off to the sink (0 when no pose)
  bool pose = false;           // a pose was published
};

// The capture -> tracking lane's policy: a camera, or a recording paced like one, cannot wait for
// tracking, so when tracking falls behind the oldest waiting frame goes (counted). A recording
// read as fast as possible (pace: fast) waits instead, so that every frame is tracked.
LanePolicy capture_policy(const SourceConfig& source);

enum class RunOutcome {
  kRunning,
  kFinished,  // the source ended and the exploration was finished
  kStopped,   // request_stop()
  kFailed,    // the source failed for good or a stage threw; failure() says why
};

class ServerCommands;

// Large class: the wiring of the server's stages (capture, decode, tracking, mapping, publishing,
// densification) and the status built from all of their statistics. Each method is one stage's
// glue; what ties them together is the state they share (the SLAM system and its lock, the run
// state the status reports), so it stays one class. The commands are ServerCommands; the map
// message map_message.hpp; the stages are core/base's Lane and Stage.
class ServerPipeline {
 public:
  // `source` is open; `camera` matches its frame size; `registry` may be null when
  // slam.densify.enabled is false. Throws ConfigError for unknown plugins.
  ServerPipeline(ServerConfig config, std::unique_ptr<ReconnectingSource> source, const CameraIntrinsics& camera,
                 PublishSink& sink, PluginRegistry* registry);
  ~ServerPipeline();  // request_stop() + join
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

  // The command topic, SIGHUP and the saves at exit (server_commands.hpp).
  ServerCommands& commands() { return *commands_; }
  transport::Status status() const;
  // Waits until published samples reached subscribers (see PublishSink::flush).
  bool flush_publishing(std::chrono::milliseconds timeout);

  // What the command handler acts on; each is thread-safe and may run while frames are tracked.
  ServerConfig config() const;
  void update_config(const std::function<void(ServerConfig&)>& edit);
  const CameraIntrinsics& intrinsics() const { return intrinsics_; }
  PublishSink& sink() { return sink_; }
  DenseController* dense() { return dense_.get(); }  // null when densification is disabled
  // The newest map snapshot; settled_map() first lets mapping finish the keyframes it has (tracking
  // waits for that: one local BA at most).
  MapSnapshotPtr current_map() const;
  MapSnapshotPtr settled_map();
  // A consistent copy of the settled map (between two frames, mapping idle); null before the
  // tracker initialised.
  std::shared_ptr<const Map> copy_of_map();
  // A fresh SLAM system (from the current config); late outputs of the old map are ignored, the
  // run state starts over and subscribers' keyframe path and sparse map are emptied.
  void start_new_map(const std::string& why);
  // The keyframe path and sparse map of `snapshot`, on the publishing stage.
  void publish_snapshot(const MapSnapshotPtr& snapshot);
  // The newest tracked frame's timestamp (stamps of what the commands publish).
  double last_stamp() const;
  // When the newest frame was tracked (steady clock; the epoch before the first).
  std::chrono::steady_clock::time_point last_frame_time() const;
  // finish_exploration's outcome for the status: finished or not, the published dense cloud's size
  // and its held-out-view check (null: not measured).
  void set_exploration_finished(bool finished, std::uint64_t dense_points = 0, const HeldOutReport* quality = nullptr);
  void add_postprocess_time(double ms);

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
  void dense_update_loop();  // progressive dense clouds (transport.dense_update_period_ms)
  Prepared decode(const Job& job);
  void track(const Prepared& p);
  void on_mapping_output(const MappingOutput& out, std::uint64_t generation);
  void publish_map(const MapSnapshotPtr& snapshot);
  void make_slam();  // slam_mutex_ held
  void end_run(RunOutcome outcome, const std::string& why);

  mutable std::mutex config_mutex_;  // guards config_ (commands and SIGHUP change parts of it)
  ServerConfig config_;
  std::unique_ptr<ReconnectingSource> source_;
  CameraIntrinsics intrinsics_;
  PinholeCamera camera_;
  cv::Mat fov_mask_;
  PublishSink& sink_;
  const bool frames_wanted_;  // the sink shows tracked frames (OpenIGTLink IMAGE)
  std::unique_ptr<DenseController> dense_;

  // Tracking owns the SLAM system; commands that need the map between frames take this lock.
  mutable std::mutex slam_mutex_;
  std::unique_ptr<SlamSystem> slam_;
  std::atomic<std::uint64_t> map_generation_{0};  // bumped by reset: late outputs of the old map are ignored

  Lane<CapturedFramePtr> capture_queue_;
  std::unique_ptr<Graph> graph_;
  mutable std::mutex flight_mutex_;
  std::condition_variable flight_cv_;
  int in_flight_ = 0;
  int max_in_flight_ = 2;

  std::unique_ptr<Stage<std::function<void()>>> publish_;  // publishing of map snapshots (latest-wins)
  StageStats capture_stats_{"capture"};
  StageStats decode_stats_{"preprocess"};
  StageStats tracking_stats_{"tracking"};
  std::atomic<std::uint64_t> tracking_cpu_us_{0};  // CPU of every track() call (status: tracking cpu_s)
  StageStats pose_stats_{"publish_pose"};
  StageStats latency_stats_{"capture_to_pose"};
  StageStats postprocess_stats_{"postprocess"};
  std::atomic<std::uint64_t> poses_published_{0};
  std::function<void(const FrameTiming&)> frame_timing_;  // set before start(), then only read

  mutable std::mutex state_mutex_;  // guards the fields below
  std::string tracking_state_ = "NOT_INITIALIZED";
  std::string tracking_reason_;
  std::uint32_t keyframes_ = 0;
  std::uint64_t map_id_ = 0;  // of the last snapshot: the map poses and clouds are in
  std::uint64_t sparse_points_ = 0, dense_points_ = 0;
  double dense_agreement_ = -1, dense_median_relative_ = -1, dense_coverage_ = -1;  // -1: not measured
  bool exploration_finished_ = false;
  double last_stamp_ = 0.0;  // timestamp of the newest tracked frame
  std::chrono::steady_clock::time_point last_frame_time_{};  // when it was tracked
  double fps_ = 0.0;
  RunOutcome outcome_ = RunOutcome::kRunning;
  std::string failure_;
  bool source_ended_ = false;
  std::condition_variable done_cv_;

  std::atomic<bool> stop_{false};
  std::atomic<bool> started_{false};
  std::mutex status_mutex_;
  std::condition_variable status_cv_;
  bool shutdown_ = false;  // guarded by status_mutex_: ends the status thread
  int done_fd_ = -1;
  std::unique_ptr<ServerCommands> commands_;
  std::thread capture_thread_, feed_thread_, status_thread_, dense_update_thread_;
};

}  // namespace qdslam::server
