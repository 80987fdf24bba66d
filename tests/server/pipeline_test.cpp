// The server's stage graph without a network (a recording sink): a finite recording runs to the
// end and finishes the exploration (dense cloud published), then the commands act on that real
// pipeline; a camera faster than tracking loses its OLDEST frames and every frame is accounted
// for; a stop request ends a paced run early; the status carries every stage.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "core/dense/plugin_registry.hpp"
#include "core/io/calibration.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/ply.hpp"
#include "core/map/map_file.hpp"
#include "server/commands.hpp"
#include "server/pipeline/server_commands.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"
#include "server/sources/source_factory.hpp"
#include "server_test_util.hpp"

namespace qdslam::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using test::RecordingSink;

using test::small_config;

std::set<std::string> stage_names(const transport::Status& s) {
  std::set<std::string> n;
  for (const auto& st : s.stages) n.insert(st.name);
  return n;
}

TEST(ServerPipeline, FiniteRecordingRunsToTheEndThenCommandsActOnIt) {
  testing::TempDir out;
  ServerConfig cfg = small_config();
  cfg.output.directory = out.str("out");
  constexpr int kFrames = 60;
  cfg.source.max_frames = kFrames;
  // Only the final cloud: a sweep that takes over a second on a loaded machine would otherwise also
  // publish a growing one (tested in server_e2e).
  cfg.transport.dense_update_period_ms = 0;
  OpenedSource opened = open_source(cfg);
  RecordingSink sink;
  ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, &PluginRegistry::instance());
  p.start();
  ASSERT_EQ(p.wait(), RunOutcome::kFinished) << p.failure();

  // pace: fast waits for tracking: nothing dropped, every frame tracked.
  EXPECT_EQ(p.frames_captured(), static_cast<std::uint64_t>(kFrames));
  EXPECT_EQ(p.frames_dropped(), 0u);
  EXPECT_EQ(p.frames_tracked(), static_cast<std::uint64_t>(kFrames));
  ASSERT_TRUE(p.flush_publishing(10s));
  const test::Recorded rec = sink.copy();
  EXPECT_EQ(rec.poses.size(), p.poses_published());
  EXPECT_GE(rec.poses.size(), static_cast<std::size_t>(kFrames) * 9 / 10) << "most frames tracked";
  for (std::size_t i = 1; i < rec.poses.size(); ++i) EXPECT_GT(rec.poses[i].timestamp, rec.poses[i - 1].timestamp);
  ASSERT_FALSE(rec.keyframe_paths.empty());
  EXPECT_GE(rec.keyframe_paths.back().size(), 3u);
  ASSERT_FALSE(rec.sparse_maps.empty());
  EXPECT_GT(rec.sparse_maps.back()->size(), 100u);
  EXPECT_TRUE(rec.sparse_maps.back()->has_normals());
  ASSERT_EQ(rec.dense_clouds.size(), 1u) << "the final dense cloud, once";
  EXPECT_GT(rec.dense_clouds.back()->size(), rec.sparse_maps.back()->size()) << "denser than the sparse map";
  const transport::Status st = p.status();
  EXPECT_TRUE(st.exploration_finished);
  EXPECT_EQ(st.source_state, "finished");
  EXPECT_GT(st.keyframes, 2u);
  EXPECT_GT(st.dense_points, 0u);
  // One map, the one the final snapshot came from.
  EXPECT_EQ(st.maps, 1u);
  EXPECT_EQ(st.maps_merged, 0u);
  EXPECT_EQ(st.maps_in_atlas, 0u);
  EXPECT_NE(st.map_id, 0u);
  // The held-out-view check of the final cloud: measured, and the synthetic sweep's keyframes agree.
  EXPECT_GT(st.dense_agreement, 0.3);
  EXPECT_LE(st.dense_agreement, 1.0);
  EXPECT_GT(st.dense_median_relative, 0.0);
  EXPECT_LT(st.dense_median_relative, 0.05);
  EXPECT_GT(st.dense_coverage, 0.05);
  EXPECT_LE(st.dense_coverage, 1.0);
  EXPECT_EQ(stage_names(st),
            (std::set<std::string>{"capture", "preprocess", "tracking", "local_mapping", "densify", "postprocess",
                                   "dense_lag", "publish_pose", "publish_map", "capture_to_pose", "process"}))
      << "sequential mapping: no background global BA";
  double tracking_cpu = 0, process_cpu = 0;
  for (const auto& s : st.stages) {
    if (s.name == "tracking") {
      EXPECT_EQ(s.processed, static_cast<std::uint64_t>(kFrames));
      EXPECT_GT(s.latency_p50_ms, 0.0);
      EXPECT_GE(s.latency_p99_ms, s.latency_p50_ms);
      tracking_cpu = s.cpu_s;
    }
    if (s.name == "process") process_cpu = s.cpu_s;
    if (s.name == "local_mapping") {
      EXPECT_GT(s.processed, 0u);
    }
    if (s.name == "densify") {
      EXPECT_GT(s.processed, 0u);
    }
    if (s.name == "dense_lag") {
      EXPECT_GT(s.processed, 0u) << "keyframes whose lag was measured";
      EXPECT_GT(s.latency_p99_ms, 0.0);
      EXPECT_GE(s.latency_p99_ms, s.latency_p50_ms);
    }
  }
  // CPU times for the stages' shares: tracking's calls, within the whole process's.
  EXPECT_GT(tracking_cpu, 0.0);
  EXPECT_GT(process_cpu, tracking_cpu);

  // The commands, on the finished server.
  auto cmd = [&](const std::string& c, const std::string& a = "") {
    transport::Command command;
    command.request_id = 1;
    command.command = c;
    command.argument = a;
    return dispatch_command(p.commands(), command);
  };

  auto r = cmd("save_map", "maps/run.qdmap");  // relative: under output.directory
  ASSERT_TRUE(r.ok) << r.message;
  const LoadedMap loaded = load_map(out.str("out/maps/run.qdmap"));
  EXPECT_EQ(loaded.map->keyframe_count(), p.status().keyframes);
  EXPECT_EQ(loaded.camera.width, 320);

  r = cmd("save_cloud", out.str("cloud.ply"));
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_NE(r.message.find("post-processed"), std::string::npos);
  EXPECT_EQ(read_ply_cloud(out.str("cloud.ply")).size(), p.status().dense_points);
  EXPECT_FALSE(cmd("save_cloud", out.str("cloud.xyz")).ok);

  r = cmd("get_config");
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(parse_server_config(r.payload, "get_config").source.path, test::synth_sequence());

  r = cmd("set_matcher", "no_such_matcher");
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("no_such_matcher"), std::string::npos);
  EXPECT_NE(r.message.find("ncc"), std::string::npos) << "lists what exists: " << r.message;
  EXPECT_TRUE(cmd("set_matcher", "ncc").ok);
  EXPECT_FALSE(cmd("set_denoiser", "no_such_denoiser").ok);
  EXPECT_TRUE(cmd("set_denoiser", "none").ok);
  EXPECT_NE(cmd("get_config").payload.find("denoiser: none"), std::string::npos);

  EXPECT_TRUE(cmd("stop_densification").ok);
  EXPECT_TRUE(cmd("start_densification").ok);
  EXPECT_FALSE(p.status().exploration_finished);
  r = cmd("finish_exploration");
  ASSERT_TRUE(r.ok) << r.message;
  // It says when its cloud came and how far the cloud lagged the camera.
  EXPECT_NE(r.message.find("ms after the last tracked frame"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("cloud lag behind the camera p50"), std::string::npos) << r.message;
  EXPECT_TRUE(p.status().exploration_finished);
  EXPECT_EQ(sink.locked([](RecordingSink& s) { return s.dense_clouds.size(); }), 2u);

  r = cmd("reset");
  ASSERT_TRUE(r.ok) << r.message;
  ASSERT_TRUE(p.flush_publishing(10s));
  const transport::Status reset_status = p.status();
  EXPECT_EQ(reset_status.keyframes, 0u);
  EXPECT_EQ(reset_status.dense_points, 0u);
  EXPECT_EQ(reset_status.dense_agreement, -1.0) << "a new map has no measured cloud";
  EXPECT_FALSE(reset_status.exploration_finished);
  const test::Recorded after = sink.copy();
  ASSERT_FALSE(after.sparse_maps.empty());
  EXPECT_TRUE(after.sparse_maps.back()->empty());
  EXPECT_TRUE(after.keyframe_paths.back().empty());
  EXPECT_TRUE(after.dense_clouds.back()->empty());
  r = cmd("save_map", "after_reset.qdmap");
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("no map"), std::string::npos);
  EXPECT_FALSE(cmd("save_cloud", "empty.ply").ok);
}

// A camera double that has all its frames ready at once (raw YUYV, like a UVC camera) and hands
// them out without waiting: far faster than tracking, so the camera -> tracking queue overflows.
class BurstCamera final : public CaptureSource {
 public:
  explicit BurstCamera(std::vector<RawImage> frames) : frames_(std::move(frames)) {}
  void open() override {}
  Result next(std::chrono::milliseconds) override {
    if (next_ >= frames_.size()) return {Status::kEnd, {}};
    Result r;
    r.status = Status::kFrame;
    r.frame.timestamp = static_cast<double>(next_) / 30.0;
    r.frame.captured_at = std::chrono::steady_clock::now();
    r.frame.raw = frames_[next_++];
    return r;
  }
  void close() override {}
  void interrupt() override {}
  std::string description() const override { return "burst camera"; }
  SourceFormat format() const override { return {320, 240, "yuyv", 30}; }

 private:
  std::vector<RawImage> frames_;
  std::size_t next_ = 0;
};

TEST(ServerPipeline, CameraFasterThanTrackingDropsTheOldestFramesAndCountsThem) {
  auto seq = open_dataset(test::synth_sequence());
  const CameraIntrinsics intrinsics = *seq->calibration();
  std::vector<RawImage> frames;
  while (auto f = seq->next()) frames.push_back(test::encode_yuyv(f->image));
  const std::size_t n = frames.size();
  // A corrupt frame in the stream (a YUYV buffer cut short) is counted, never tracked.
  frames[5].bytes.resize(100);
  frames[5].planes[0].size = 100;

  ServerConfig cfg = small_config();
  cfg.source.kind = "v4l2";  // live: never waits for tracking
  cfg.pipeline.mapping = "threaded";
  cfg.source.queue_capacity = 2;
  cfg.slam.densify.enabled = false;
  RecordingSink sink;
  auto source =
      std::make_unique<ReconnectingSource>(std::make_unique<BurstCamera>(std::move(frames)), ReconnectPolicy{});
  source->open();
  ServerPipeline p(cfg, std::move(source), intrinsics, sink, nullptr);
  p.start();
  ASSERT_EQ(p.wait(), RunOutcome::kFinished) << p.failure();

  EXPECT_EQ(p.frames_captured(), n);
  EXPECT_GT(p.frames_dropped(), 0u) << "tracking is slower than the burst";
  const transport::Status st = p.status();
  std::uint64_t decode_dropped = 0, decoded = 0;
  bool global_ba = false;
  for (const auto& s : st.stages) {
    if (s.name == "capture") {
      EXPECT_EQ(s.dropped, p.frames_dropped());
      EXPECT_EQ(s.queue_capacity, 2u);
    }
    if (s.name == "global_ba") {
      // Threaded mapping has the background global BA's row: one BA per loop closed or map merged.
      global_ba = true;
      EXPECT_EQ(s.processed, st.loops_closed + st.maps_merged);
      EXPECT_EQ(s.queue_capacity, 1u);
    }
    if (s.name == "preprocess") {
      decode_dropped = s.dropped;
      decoded = s.processed;
    }
  }
  EXPECT_TRUE(global_ba) << "the status has a global_ba row";
  // Every captured frame is dropped in the queue, rejected by decoding, or tracked.
  EXPECT_EQ(p.frames_dropped() + decode_dropped + p.frames_tracked(), n);
  EXPECT_EQ(decoded, p.frames_tracked());
  // Densification is off: the exploration finishes with the sparse map only.
  ASSERT_TRUE(p.flush_publishing(10s));
  EXPECT_TRUE(st.exploration_finished);
  EXPECT_EQ(sink.locked([](RecordingSink& s) { return s.dense_clouds.size(); }), 0u);
  EXPECT_EQ(st.dense_points, 0u);
}

TEST(ServerPipeline, StopRequestEndsAPacedRunEarlyAndSavesOnExit) {
#if defined(__SANITIZE_THREAD__)
  // The 3 s paced source outruns tracking ten times slowed down: it drops most frames and may end
  // before 5 poses. The stop path runs under TSan in ServerE2e.SigtermMidRunStopsWithinABoundAndSaves.
  GTEST_SKIP() << "paced source too fast for tracking under ThreadSanitizer";
#endif
  testing::TempDir out;
  ServerConfig cfg = small_config();
  cfg.source.pace = "realtime";  // 90 frames = 3 s
  cfg.pipeline.mapping = "threaded";
  cfg.output.directory = out.str("out");
  cfg.output.save_map_on_exit = true;
  OpenedSource opened = open_source(cfg);
  RecordingSink sink;
  ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, &PluginRegistry::instance());
  p.start();
  ASSERT_TRUE(sink.wait_until([](RecordingSink& s) { return s.poses.size() >= 5; })) << "tracking started";
  p.request_stop();
  p.request_stop();  // idempotent
  EXPECT_EQ(p.wait(), RunOutcome::kStopped);
  EXPECT_LT(p.frames_captured(), static_cast<std::uint64_t>(test::kSynthFrames));
  EXPECT_EQ(sink.locked([](RecordingSink& s) { return s.dense_clouds.size(); }), 0u)
      << "a stop is not the end of the sweep";
  const auto written = p.commands().save_on_exit();
  ASSERT_EQ(written.size(), 1u);
  EXPECT_TRUE(fs::exists(out.str("out/map.qdmap")));
  EXPECT_NO_THROW(load_map(out.str("out/map.qdmap")));
}

TEST(ServerPipeline, StatusIsPublishedPeriodically) {
  ServerConfig cfg = small_config();
  cfg.source.pace = "realtime";
  cfg.pipeline.mapping = "threaded";
  cfg.slam.densify.enabled = false;
  OpenedSource opened = open_source(cfg);
  RecordingSink sink;
  ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, nullptr);
  p.start();
  ASSERT_TRUE(sink.wait_until([](RecordingSink& s) { return s.statuses.size() >= 3; }));
  const transport::Status s = sink.locked([](RecordingSink& r) { return r.statuses.back(); });
  EXPECT_EQ(s.source_state, "ok");
  EXPECT_GT(s.stamp, 1.6e9) << "wall-clock stamp";
  EXPECT_EQ(stage_names(s).count("densify"), 0u) << "densification is off";
  EXPECT_EQ(stage_names(s).count("tracking"), 1u);
  // The pipeline's threads carry their stage's name (what top -H and perf show).
  std::set<std::string> names;
  for (const auto& task : fs::directory_iterator("/proc/self/task")) {
    std::ifstream comm(task.path() / "comm");
    std::string name;
    if (std::getline(comm, name)) names.insert(name);
  }
  for (const char* want : {"qd:capture", "qd:feed", "qd:status", "qd:dense_update", "qd:local_mappin"})
    EXPECT_EQ(names.count(want), 1u) << want;
  p.request_stop();
  EXPECT_EQ(p.wait(), RunOutcome::kStopped);
}

TEST(ServerPipeline, UnknownPluginIsAStartupError) {
  ServerConfig cfg = small_config();
  cfg.slam.densify.matcher = "no_such_matcher";
  OpenedSource opened = open_source(cfg);
  RecordingSink sink;
  try {
    ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, &PluginRegistry::instance());
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_matcher"), std::string::npos);
  }
}

}  // namespace
}  // namespace qdslam::server
