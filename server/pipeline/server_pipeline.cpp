// ServerPipeline: the stage graph, its threads and the status (see server_pipeline.hpp). The
// command side (reset, finish_exploration, saves, plugin changes, SIGHUP) is ServerCommands.
#include "server/pipeline/server_pipeline.hpp"

#include <sys/eventfd.h>
#include <tbb/flow_graph.h>
#include <unistd.h>

#include <algorithm>
#include <ctime>

#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "core/base/stage_threads.hpp"
#include "server/pipeline/dense_controller.hpp"
#include "server/pipeline/map_message.hpp"
#include "server/pipeline/server_commands.hpp"
#include "server/pipeline/stage_status.hpp"

namespace qdslam::server {

struct ServerPipeline::Job {
  std::uint64_t order = 0;  // position in the graph (contiguous, after any capture-queue drop)
  CapturedFramePtr frame;
};

struct ServerPipeline::Prepared {
  std::uint64_t order = 0;
  CapturedFramePtr frame;
  cv::Mat image;      // decoded, the calibrated size
  std::string error;  // why the frame cannot be tracked (corrupt, wrong size)
};

struct ServerPipeline::Graph {
  tbb::flow::graph graph;
  tbb::flow::function_node<Job, Prepared> decode;
  tbb::flow::sequencer_node<Prepared> order;
  tbb::flow::function_node<Prepared, tbb::flow::continue_msg> track;

  Graph(ServerPipeline& p, int decode_threads)
      : decode(graph, static_cast<std::size_t>(decode_threads), [&p](const Job& j) { return p.decode(j); }),
        order(graph, [](const Prepared& x) { return static_cast<std::size_t>(x.order); }),
        track(graph, tbb::flow::serial, [&p](const Prepared& x) {
          p.track(x);
          return tbb::flow::continue_msg();
        }) {
    tbb::flow::make_edge(decode, order);
    tbb::flow::make_edge(order, track);
  }
};

namespace {

double wall_clock_now() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace

LanePolicy capture_policy(const SourceConfig& s) {
  const bool fast = (s.kind == "dataset" || s.kind == "video") && s.pace == "fast";
  return fast ? LanePolicy::kBlocking : LanePolicy::kDropOldest;
}

ServerPipeline::ServerPipeline(ServerConfig config, std::unique_ptr<ReconnectingSource> source,
                               const CameraIntrinsics& camera, PublishSink& sink, PluginRegistry* registry)
    : config_(std::move(config)),
      source_(std::move(source)),
      intrinsics_(camera),
      camera_(camera),
      fov_mask_(source_->fov_mask()),
      sink_(sink),
      frames_wanted_(sink.wants_frames()),
      capture_queue_(capture_policy(config_.source), static_cast<std::size_t>(config_.source.queue_capacity)) {
  if (config_.slam.densify.enabled) {
    if (!registry) throw Error("densification is enabled but no plugin registry was given");
    dense_ = std::make_unique<DenseController>(DenseSettings{config_.slam.densify, config_.slam.postprocess}, camera_,
                                               *registry);
  }
  max_in_flight_ = config_.source.decode_threads + 1;
  done_fd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (done_fd_ < 0) throw Error("eventfd failed");
  graph_ = std::make_unique<Graph>(*this, config_.source.decode_threads);
  publish_ = std::make_unique<Stage<std::function<void()>>>(
      StageOptions{"publish_map", LanePolicy::kLatestWins, 1, RunMode::kThreaded},
      [](std::function<void()>& job) { job(); });
  commands_ = std::make_unique<ServerCommands>(*this);
  std::lock_guard lock(slam_mutex_);
  make_slam();
}

ServerPipeline::~ServerPipeline() {
  request_stop();
  if (capture_thread_.joinable()) capture_thread_.join();
  if (feed_thread_.joinable()) feed_thread_.join();
  {
    std::lock_guard lock(status_mutex_);
    shutdown_ = true;
    status_cv_.notify_all();
  }
  if (status_thread_.joinable()) status_thread_.join();
  if (dense_update_thread_.joinable()) dense_update_thread_.join();
  {
    // Joins the mapping thread, whose callback uses the members below.
    std::lock_guard lock(slam_mutex_);
    slam_.reset();
  }
  publish_.reset();
  dense_.reset();
  if (done_fd_ >= 0) ::close(done_fd_);
}

void ServerPipeline::make_slam() {
  slam_.reset();
  const std::uint64_t generation = ++map_generation_;
  SystemConfig slam_config;
  RunMode mode;
  {
    std::lock_guard lock(config_mutex_);
    slam_config = config_.slam;
    mode = config_.pipeline.mapping == "sequential" ? RunMode::kSequential : RunMode::kThreaded;
  }
  slam_ = std::make_unique<SlamSystem>(slam_config, camera_, mode);
  slam_->on_mapping_output([this, generation](const MappingOutput& out) { on_mapping_output(out, generation); });
}

void ServerPipeline::start() {
  if (started_.exchange(true)) return;
  // Named for top -H and perf. The feed thread hands frames to the flow graph (tracking runs on
  // TBB's workers); when a recording ends it finishes the exploration.
  const auto named = [](const char* name, auto loop) {
    return std::thread([name, loop] {
      set_thread_name(name);
      loop();
    });
  };
  capture_thread_ = named("capture", [this] { capture_loop(); });
  feed_thread_ = named("feed", [this] { feed_loop(); });
  status_thread_ = named("status", [this] { status_loop(); });
  dense_update_thread_ = named("dense_update", [this] { dense_update_loop(); });
}

void ServerPipeline::request_stop() {
  if (stop_.exchange(true)) return;
  source_->interrupt();
  if (!started_) end_run(RunOutcome::kStopped, "");
}

RunOutcome ServerPipeline::wait() {
  std::unique_lock lock(state_mutex_);
  done_cv_.wait(lock, [&] { return outcome_ != RunOutcome::kRunning; });
  return outcome_;
}

RunOutcome ServerPipeline::outcome() const {
  std::lock_guard lock(state_mutex_);
  return outcome_;
}

std::string ServerPipeline::failure() const {
  std::lock_guard lock(state_mutex_);
  return failure_;
}

void ServerPipeline::end_run(RunOutcome outcome, const std::string& why) {
  {
    std::lock_guard lock(state_mutex_);
    if (outcome_ != RunOutcome::kRunning) return;
    outcome_ = outcome;
    failure_ = why;
    done_cv_.notify_all();
  }
  const std::uint64_t one = 1;
  [[maybe_unused]] const auto n = ::write(done_fd_, &one, sizeof one);
}

void ServerPipeline::capture_loop() {
  std::string failure;
  bool ended = false;
  try {
    while (!stop_) {
      CaptureSource::Result r = source_->next(std::chrono::milliseconds(200));
      if (r.status == CaptureSource::Status::kEnd) {
        ended = true;
        break;
      }
      if (r.status != CaptureSource::Status::kFrame) continue;
      capture_stats_.add_processed();
      if (r.frame.raw) capture_stats_.add_latency(std::max(0.0, 1000.0 * (wall_clock_now() - r.frame.timestamp)));
      // By the lane's policy (capture_policy): drops the oldest frame when live, waits when not.
      capture_queue_.push(std::make_shared<const CapturedFrame>(std::move(r.frame)));
    }
  } catch (const std::exception& e) {
    failure = e.what();
    log().error("capture: {}", failure);
  }
  {
    std::lock_guard lock(state_mutex_);
    source_ended_ = ended;
    if (!failure.empty()) failure_ = failure;
  }
  capture_queue_.close();
}

void ServerPipeline::feed_loop() {
  std::uint64_t order = 0;
  while (auto frame = capture_queue_.pop()) {
    {
      std::unique_lock lock(flight_mutex_);
      flight_cv_.wait(lock, [&] { return in_flight_ < max_in_flight_; });
      ++in_flight_;
    }
    graph_->decode.try_put(Job{order++, std::move(*frame)});
  }
  graph_->graph.wait_for_all();

  std::string failure;
  bool ended;
  {
    std::lock_guard lock(state_mutex_);
    failure = failure_;
    ended = source_ended_;
  }
  try {
    MapSnapshotPtr map;
    {
      std::lock_guard lock(slam_mutex_);
      slam_->flush();
      map = slam_->map();
    }
    if (map) publish_snapshot(map);
    if (ended && !stop_ && failure.empty()) {
      log().info("source finished after {} frames ({} dropped, {} tracked): finishing the exploration",
                 capture_stats_.processed(), capture_queue_.dropped(), tracking_stats_.processed());
      log().info("{}", commands_->finish_exploration());
    }
  } catch (const std::exception& e) {
    failure = e.what();
    log().error("end of run: {}", failure);
  }
  publish_->flush(std::chrono::seconds(30));
  if (!failure.empty()) {
    end_run(RunOutcome::kFailed, failure);
  } else if (ended && !stop_) {
    end_run(RunOutcome::kFinished, "");
  } else {
    end_run(RunOutcome::kStopped, "");
  }
}

ServerPipeline::Prepared ServerPipeline::decode(const Job& job) {
  Prepared p;
  p.order = job.order;
  p.frame = job.frame;
  const auto t0 = std::chrono::steady_clock::now();
  try {
    p.image = job.frame->raw ? decode_frame(*job.frame->raw) : job.frame->image;
    if (p.image.cols != camera_.width() || p.image.rows != camera_.height()) {
      p.error = "frame is " + std::to_string(p.image.cols) + "x" + std::to_string(p.image.rows) +
                " but the calibration is for " + std::to_string(camera_.width()) + "x" +
                std::to_string(camera_.height());
      p.image.release();
    }
  } catch (const std::exception& e) {
    p.error = e.what();
  }
  decode_stats_.add_latency(ms_since(t0));
  return p;
}

void ServerPipeline::track(const Prepared& p) {
  struct Release {
    ServerPipeline& self;
    ~Release() {
      std::lock_guard lock(self.flight_mutex_);
      --self.in_flight_;
      self.flight_cv_.notify_one();
    }
  } release{*this};

  if (!p.error.empty()) {
    decode_stats_.add_dropped();
    // A device that sends corrupt frames sends many: the first of a run of them is a warning.
    if (decode_stats_.dropped() <= 3 || decode_stats_.dropped() % 100 == 0) {
      log().warn("frame {} not tracked: {} ({} so far)", p.frame->sequence, p.error, decode_stats_.dropped());
    }
    return;
  }
  decode_stats_.add_processed();
  const bool timed = static_cast<bool>(frame_timing_);
  const double cpu0 = thread_cpu_ms();
  const auto t0 = std::chrono::steady_clock::now();
  TrackingOutput out;
  try {
    std::lock_guard lock(slam_mutex_);
    out = slam_->track(p.image, static_cast<std::size_t>(p.frame->sequence), p.frame->timestamp, fov_mask_);
  } catch (const std::exception& e) {
    tracking_stats_.add_dropped();
    log().error("tracking frame {}: {}", p.frame->sequence, e.what());
    return;
  }
  FrameTiming timing;
  timing.track_ms = ms_since(t0);
  timing.track_cpu_ms = thread_cpu_ms() - cpu0 + out.cpu.other_threads_ms;  // its parallel work included
  tracking_cpu_us_ += static_cast<std::uint64_t>(timing.track_cpu_ms * 1e3);
  tracking_stats_.add_latency(timing.track_ms);
  tracking_stats_.add_processed();
  if (out.skipped) tracking_stats_.add_dropped();
  {
    std::lock_guard lock(state_mutex_);
    tracking_state_ = to_string(out.state);
    if (out.state_changed || out.skipped) tracking_reason_ = out.reason;
    last_stamp_ = p.frame->timestamp;
    last_frame_time_ = std::chrono::steady_clock::now();
  }
  if (out.state_changed || out.skipped)
    log().info("frame {}: {} — {}", out.frame_index, to_string(out.state), out.reason);
  if (out.T_w_c) {
    const auto tp = std::chrono::steady_clock::now();
    sink_.pose({p.frame->timestamp, *out.T_w_c});
    timing.publish_pose_ms = ms_since(tp);
    timing.pose = true;
    pose_stats_.add_latency(timing.publish_pose_ms);
    pose_stats_.add_processed();
    ++poses_published_;
  }
  if (frames_wanted_) sink_.frame(p.frame->timestamp, p.image, out.tracked_points);
  latency_stats_.add_latency(ms_since(p.frame->captured_at));
  latency_stats_.add_processed();
  if (timed) {
    timing.sequence = p.frame->sequence;
    frame_timing_(timing);
  }
}

ServerConfig ServerPipeline::config() const {
  std::lock_guard lock(config_mutex_);
  return config_;
}

void ServerPipeline::update_config(const std::function<void(ServerConfig&)>& edit) {
  std::lock_guard lock(config_mutex_);
  edit(config_);
}

MapSnapshotPtr ServerPipeline::current_map() const {
  std::lock_guard lock(slam_mutex_);
  return slam_->map();
}

MapSnapshotPtr ServerPipeline::settled_map() {
  std::lock_guard lock(slam_mutex_);
  slam_->flush();
  return slam_->map();
}

std::shared_ptr<const Map> ServerPipeline::copy_of_map() {
  std::lock_guard lock(slam_mutex_);
  slam_->flush();
  const auto map = slam_->owned_map();
  if (!map || map->keyframe_count() == 0) return nullptr;
  return std::make_shared<const Map>(*map);
}

void ServerPipeline::start_new_map(const std::string& why) {
  {
    std::lock_guard lock(slam_mutex_);
    make_slam();
  }
  double stamp;
  {
    std::lock_guard lock(state_mutex_);
    keyframes_ = 0;
    map_id_ = 0;
    sparse_points_ = 0;
    dense_points_ = 0;
    dense_agreement_ = dense_median_relative_ = dense_coverage_ = -1.0;
    exploration_finished_ = false;
    tracking_state_ = "NOT_INITIALIZED";
    tracking_reason_ = why;
    stamp = last_stamp_;
  }
  // Subscribers see the reset: the transient-local keyframe path and sparse map are emptied.
  publish_->post([this, stamp] {
    sink_.keyframes(stamp, {});
    sink_.sparse_map(stamp, std::make_shared<PointCloud>());
  });
}

void ServerPipeline::publish_snapshot(const MapSnapshotPtr& snapshot) {
  publish_->post([this, snapshot] { publish_map(snapshot); });
}

double ServerPipeline::last_stamp() const {
  std::lock_guard lock(state_mutex_);
  return last_stamp_;
}

std::chrono::steady_clock::time_point ServerPipeline::last_frame_time() const {
  std::lock_guard lock(state_mutex_);
  return last_frame_time_;
}

void ServerPipeline::set_exploration_finished(bool finished, std::uint64_t dense_points, const HeldOutReport* quality) {
  std::lock_guard lock(state_mutex_);
  exploration_finished_ = finished;
  dense_points_ = dense_points;
  dense_agreement_ = quality ? quality->agreeing_fraction : -1.0;
  dense_median_relative_ = quality ? quality->median_relative : -1.0;
  dense_coverage_ = quality ? quality->coverage : -1.0;
}

void ServerPipeline::add_postprocess_time(double ms) {
  postprocess_stats_.add_latency(ms);
  postprocess_stats_.add_processed();
}

StageTimings ServerPipeline::slam_timings() const {
  std::lock_guard lock(slam_mutex_);
  return slam_ ? slam_->timings() : StageTimings{};
}

void ServerPipeline::on_mapping_output(const MappingOutput& out, std::uint64_t generation) {
  if (generation != map_generation_) return;  // the map this came from was reset
  if (!out.snapshot) {
    std::lock_guard lock(state_mutex_);
    keyframes_ = 0;
    map_id_ = 0;
    sparse_points_ = 0;
    return;
  }
  {
    std::lock_guard lock(state_mutex_);
    keyframes_ = static_cast<std::uint32_t>(out.snapshot->keyframes.size());
    sparse_points_ = out.snapshot->landmarks.size();
    map_id_ = out.snapshot->map_id;
  }
  publish_snapshot(out.snapshot);
  if (dense_) dense_->add_snapshot(out.snapshot);
}

void ServerPipeline::publish_map(const MapSnapshotPtr& map) {
  SparseMapMessage m = sparse_map_message(*map);
  sink_.keyframes(m.stamp, m.keyframes);
  sink_.sparse_map(m.stamp, std::move(m.cloud));
}

void ServerPipeline::status_loop() {
  std::uint64_t last_tracked = tracking_stats_.processed();
  auto last_time = std::chrono::steady_clock::now();
  for (;;) {
    int period_ms;
    {
      std::lock_guard lock(config_mutex_);
      period_ms = config_.transport.status_period_ms;
    }
    {
      std::unique_lock lock(status_mutex_);
      if (status_cv_.wait_for(lock, std::chrono::milliseconds(period_ms), [&] { return shutdown_; })) return;
    }
    const auto now = std::chrono::steady_clock::now();
    const std::uint64_t tracked = tracking_stats_.processed();
    const double dt = std::chrono::duration<double>(now - last_time).count();
    {
      std::lock_guard lock(state_mutex_);
      fps_ = dt > 0 ? static_cast<double>(tracked - last_tracked) / dt : 0.0;
    }
    last_tracked = tracked;
    last_time = now;
    try {
      sink_.status(status());
    } catch (const std::exception& e) {
      log().warn("status: {}", e.what());
    }
  }
}

// The growing cloud during the sweep: the densifier's background post-processes the fused cloud
// whenever it has no pair waiting (for finish()); that cloud is published when it is newer than
// the last one, at most once per period. Nothing is computed here, so a subscriber costs the
// pipeline only the publication (latest-wins: a slow subscriber never holds it up).
void ServerPipeline::dense_update_loop() {
  std::uint64_t version = 0;
  for (;;) {
    int period_ms;
    {
      std::lock_guard lock(config_mutex_);
      period_ms = config_.transport.dense_update_period_ms;
    }
    {
      std::unique_lock lock(status_mutex_);
      // Off (0): look again now and then, a SIGHUP may turn it on.
      if (status_cv_.wait_for(lock, std::chrono::milliseconds(period_ms > 0 ? period_ms : 1000),
                              [&] { return shutdown_; }))
        return;
    }
    if (period_ms <= 0 || !dense_) continue;
    {
      std::lock_guard lock(state_mutex_);
      if (exploration_finished_) continue;
    }
    try {
      const double stamp = last_stamp();
      dense_->publish_progress(version, [&](std::shared_ptr<const PointCloud> c) {
        log().debug("dense update: {} points", c->size());
        sink_.dense_cloud(stamp, std::move(c));
      });
    } catch (const std::exception& e) {
      log().warn("dense update: {}", e.what());
    }
  }
}

transport::Status ServerPipeline::status() const {
  transport::Status st;
  st.stamp = wall_clock_now();
  st.stages.push_back(stage_status(capture_stats_, capture_queue_.size(), capture_queue_.capacity()));
  st.stages.back().dropped = capture_queue_.dropped();
  {
    std::size_t depth;
    {
      std::lock_guard lock(flight_mutex_);
      depth = static_cast<std::size_t>(std::max(in_flight_, 0));
    }
    st.stages.push_back(stage_status(decode_stats_, depth, static_cast<std::size_t>(max_in_flight_)));
  }
  st.stages.push_back(stage_status(tracking_stats_));
  st.stages.back().cpu_s = static_cast<double>(tracking_cpu_us_.load()) / 1e6;
  {
    // Every mapping request (initial map, keyframes, reset), its wall time, and the requests waiting.
    std::lock_guard lock(slam_mutex_);
    if (slam_) {
      st.stages.push_back(stage_status(slam_->mapping_stage()));
      if (const GlobalBaStage* g = slam_->global_ba()) {
        // The global BAs after loops and merges, each a whole BA (seconds on a large map).
        st.stages.push_back(stage_status(g->stage()));
        st.stages.back().cpu_s = g->stats().cpu_ms / 1e3;
      }
      st.maps = static_cast<std::uint32_t>(slam_->maps_started());
      st.maps_in_atlas = static_cast<std::uint32_t>(slam_->atlas_maps());
      st.maps_merged = static_cast<std::uint32_t>(slam_->maps_merged());
      st.loops_closed = static_cast<std::uint32_t>(slam_->loops_closed());
    }
  }
  if (dense_) {
    const DensifyStats d = dense_->stats();
    transport::StageStatus s;
    s.name = "densify";
    // The densifier reports totals: the mean time per pair stands in for both percentiles.
    const double per_pair = d.pairs_done ? (d.feature_ms + d.propagation_ms) / static_cast<double>(d.pairs_done) : 0.0;
    s.latency_p50_ms = s.latency_p99_ms = per_pair;
    s.processed = d.pairs_done;
    s.queue_depth = static_cast<std::uint32_t>(d.pairs_pending);
    s.cpu_s = d.background_cpu_ms / 1e3;  // the background threads'; finish() runs on the caller's and TBB's
    st.stages.push_back(s);
    st.stages.push_back(stage_status(postprocess_stats_));
    // How far the published cloud lags the camera: per keyframe, from local mapping's snapshot
    // that first held it to the end of the background post-processing whose cloud first held its
    // points (the server publishes that cloud at most dense_update_period_ms later); keyframes
    // only finish_exploration published count with its end.
    transport::StageStatus lag;
    lag.name = "dense_lag";
    std::vector<double> lags = d.delivered_lag_ms();
    lag.processed = lags.size();
    lag.latency_p50_ms = percentile(lags, 0.5);
    lag.latency_p99_ms = percentile(lags, 0.99);
    st.stages.push_back(lag);
  }
  st.stages.push_back(stage_status(pose_stats_));
  st.stages.push_back(stage_status(*publish_));
  st.stages.push_back(stage_status(latency_stats_));
  sink_.add_stages(st.stages);  // the sinks' own (the OpenIGTLink endpoint)
  {
    // The whole process's CPU time, so that subscribers can tell the stages' shares.
    transport::StageStatus process;
    process.name = "process";
    process.cpu_s = process_cpu_ms() / 1e3;
    st.stages.push_back(process);
  }

  const std::uint64_t incremental_points = dense_ ? dense_->stats().points : 0;
  const SourceHealth health = source_->health();
  st.source_state = health.state;
  st.source_message = health.message;
  std::lock_guard lock(state_mutex_);
  st.tracking_state = tracking_state_;
  st.tracking_reason = tracking_reason_;
  st.fps = fps_;
  st.keyframes = keyframes_;
  st.map_id = map_id_;
  st.sparse_points = sparse_points_;
  // The published (post-processed) cloud once the exploration is finished, the densifier's fused
  // cloud while it runs.
  st.dense_points = exploration_finished_ ? dense_points_ : incremental_points;
  st.exploration_finished = exploration_finished_;
  st.dense_agreement = dense_agreement_;
  st.dense_median_relative = dense_median_relative_;
  st.dense_coverage = dense_coverage_;
  if (outcome_ == RunOutcome::kFailed && st.source_state != "failed" && !failure_.empty()) {
    st.source_message = failure_;
  }
  return st;
}

bool ServerPipeline::flush_publishing(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  if (!publish_->flush(timeout)) return false;
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
  return sink_.flush(std::max(left, std::chrono::milliseconds(0)));
}

}  // namespace qdslam::server
