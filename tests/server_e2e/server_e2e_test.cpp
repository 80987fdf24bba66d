// qdslam-server end to end, as deployed: the program on a small synthetic sequence (320x240, 60
// frames; read as fast as tracking goes, or replayed at 30 fps), a SlamSubscriber in this process, loopback-only DDS in
// a private network namespace. Checked: >= 99% of the published poses arrive, the final dense cloud arrives, every
// command round-trips (and a bad one gets an error reply), SIGHUP reloads the safe settings, SIGTERM stops the server
// within a bound, a finite run exits 0 by itself, and the exit codes of bad configs and missing devices.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>

#include "core/io/calibration.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "core/map/map_file.hpp"
#include "integration/run_program.hpp"
#include "sanitizers/bounds.hpp"
#include "server/bench/igtl_library_client.hpp"
#include "server/server_test_util.hpp"
#include "transport/bench/child_process.hpp"
#include "transport/inbox.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using transport::ChildProcess;
using test::bound;  // every wait below: ten times longer under ThreadSanitizer

// Values from DDS threads, with a bounded wait for a condition on them.
template <class T>
class Collector {
 public:
  void push(T v) {
    {
      std::lock_guard lock(mutex_);
      items_.push_back(std::move(v));
    }
    cv_.notify_all();
  }
  template <class Pred>
  bool wait(Pred pred, std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return pred(items_); });
  }
  std::vector<T> items() const {
    std::lock_guard lock(mutex_);
    return items_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<T> items_;
};

class ServerE2e : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { sequence_ = server::test::synth_sequence(); }

  void SetUp() override {
    out_ = std::make_unique<testing::TempDir>();
    options_.domain_id = qdslam::testing::test_domain();
    options_.topic_namespace = "e2e";
    options_.loopback_only = true;
  }

  // A config on the shared sequence. `fast`: read as fast as tracking goes, with sequential
  // mapping (deterministic: every frame tracked); otherwise replayed at 30 fps like a camera, with
  // threaded mapping. `output_extra` goes into the output section. Progressive dense clouds are
  // off unless `dense_update_ms` is given: the other tests count the final cloud alone.
  std::string write_config(const std::string& name, bool fast, const std::string& output_extra = "",
                           const std::string& slam_log_level = "info", int dense_update_ms = 0) const {
    const std::string path = out_->str(name);
    std::ofstream f(path);
    f << "source:\n  kind: dataset\n  path: " << sequence_ << "\n  pace: " << (fast ? "fast" : "realtime")
      << "\n  max_frames: 60\n"
      << "pipeline:\n  mapping: " << (fast ? "sequential" : "threaded") << "\n"
      << "transport:\n  domain_id: " << options_.domain_id << "\n  namespace: e2e\n  loopback_only: true\n"
      << "  status_period_ms: 200\n  dense_update_period_ms: " << dense_update_ms
      << "\n  wait_for_subscribers: 1\n  wait_for_subscribers_ms: 20000\n"
      << "output:\n  directory: " << out_->str("out") << "\n"
      << output_extra << "slam:\n  log_level: " << slam_log_level << "\n  features: {num_features: 1000}\n"
      << "  postprocess: {outlier_filter: fast_sor, denoiser: fast_mls}\n";
    return path;
  }

  static std::uint64_t published_poses(const transport::Status& s) {
    for (const auto& st : s.stages)
      if (st.name == "publish_pose") return st.processed;
    return 0;
  }

  static std::string sequence_;
  std::unique_ptr<testing::TempDir> out_;
  transport::DdsOptions options_;
};
std::string ServerE2e::sequence_;

TEST_F(ServerE2e, PosesCloudCommandsReloadAndSigterm) {
  // The collectors outlive the subscriber: its DDS threads call into them until it is destroyed.
  Collector<StampedPose> poses;
  Collector<PointCloud> dense, sparse;
  Collector<transport::Status> status;
  transport::SlamSubscriber sub(options_, "e2e-client");
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  sub.on_dense_cloud([&](double, const PointCloud& c) { dense.push(c); });
  sub.on_sparse_map([&](double, const PointCloud& c) { sparse.push(c); });
  sub.on_status([&](const transport::Status& s) { status.push(s); });

  const std::string config = write_config("server.yaml", true);
  ChildProcess server({QDSLAM_SERVER_EXE, "--config", config, "--keep-running"});
  ASSERT_TRUE(sub.wait_for_server(bound(30s)));

  // The sequence ends, the exploration is finished, the server keeps serving.
  auto finished = [](const std::vector<transport::Status>& v) { return !v.empty() && v.back().exploration_finished; };
  ASSERT_TRUE(status.wait(finished, bound(90s))) << "no status with exploration_finished";
  const transport::Status last = status.items().back();
  EXPECT_EQ(last.source_state, "finished");
  const std::uint64_t published = published_poses(last);
  EXPECT_GE(published, 54u) << "most of the 60 frames tracked";
  poses.wait([&](const auto& v) { return v.size() >= published; }, bound(5s));
  const auto got = poses.items();
  EXPECT_GE(static_cast<double>(got.size()), std::ceil(0.99 * static_cast<double>(published)))
      << got.size() << " of " << published << " poses received";
  EXPECT_LE(got.size(), published);
  for (std::size_t i = 1; i < got.size(); ++i) EXPECT_GT(got[i].timestamp, got[i - 1].timestamp);

  ASSERT_TRUE(dense.wait([](const auto& v) { return !v.empty() && !v.back().empty(); }, bound(30s)))
      << "final dense cloud";
  const std::size_t dense_points = dense.items().back().size();
  EXPECT_EQ(dense_points, last.dense_points);
  ASSERT_TRUE(sparse.wait([](const auto& v) { return !v.empty() && !v.back().empty(); }, bound(10s)));

  // Every command round-trips.
  auto call = [&](const std::string& c, const std::string& a = "") {
    auto r = sub.call(c, a, bound(60s));
    EXPECT_TRUE(r) << c << ": no reply";
    return r.value_or(transport::CommandReply{});
  };
  auto r = call("get_config");
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_NE(r.payload.find("namespace: e2e"), std::string::npos);
  EXPECT_EQ(r.client_id, "e2e-client");

  r = call("save_map", "run.qdmap");
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(load_map(out_->str("out/run.qdmap")).map->keyframe_count(), last.keyframes);
  r = call("save_cloud", "final.ply");
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(read_ply_cloud(out_->str("out/final.ply")).size(), dense_points);
  EXPECT_TRUE(call("set_matcher", "ncc").ok);
  r = call("set_matcher", "no_such_matcher");
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("no_such_matcher"), std::string::npos);
  EXPECT_TRUE(call("set_denoiser", "none").ok);
  EXPECT_TRUE(call("stop_densification").ok);
  EXPECT_TRUE(call("start_densification").ok);
  const std::size_t clouds_before = dense.items().size();
  r = call("finish_exploration");
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_TRUE(dense.wait([&](const auto& v) { return v.size() > clouds_before; }, bound(30s))) << "re-published";
  r = call("reset");
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_TRUE(sparse.wait([](const auto& v) { return v.back().empty(); }, bound(10s))) << "subscribers see the reset";
  // Malformed and unknown commands are error replies, and the server lives on.
  EXPECT_FALSE(call("save_map").ok);
  EXPECT_FALSE(call("reset", "everything").ok);
  EXPECT_FALSE(call("self_destruct").ok);
  EXPECT_FALSE(call("").ok);
  EXPECT_TRUE(call("get_config").ok);

  // SIGHUP: output settings and the log level are safe to reload.
  write_config("server.yaml", true, "  save_cloud_on_exit: true\n", "debug");
  server.send_signal(SIGHUP);
  const std::size_t seen = status.items().size();
  ASSERT_TRUE(status.wait([&](const auto& v) { return v.size() >= seen + 3; }, bound(10s)))
      << "still publishing status";
  r = call("get_config");
  EXPECT_NE(r.payload.find("save_cloud_on_exit: true"), std::string::npos);
  EXPECT_NE(r.payload.find("log_level: debug"), std::string::npos);

  server.send_signal(SIGTERM);
  EXPECT_EQ(server.wait(bound(30s)), std::optional<int>(0)) << "SIGTERM stops the server within the bound";
}

// transport.dense_update_period_ms: while the camera-paced sweep goes on, the growing cloud reaches
// the subscriber on dense_cloud; the last cloud it gets is finish_exploration's final one (the size
// the finished status reports), and no progressive cloud follows it.
TEST_F(ServerE2e, GrowingCloudDuringTheSweepThenTheFinalOne) {
  Collector<PointCloud> dense;
  Collector<transport::Status> status;
  std::atomic<int> before_finished{0};
  std::atomic<bool> finished_seen{false};
  transport::SlamSubscriber sub(options_, "e2e-progress");
  sub.on_status([&](const transport::Status& s) {
    if (s.exploration_finished) finished_seen = true;
    status.push(s);
  });
  sub.on_dense_cloud([&](double, const PointCloud& c) {
    if (!finished_seen && !c.empty()) ++before_finished;
    dense.push(c);
  });
  ChildProcess server(
      {QDSLAM_SERVER_EXE, "--config", write_config("progress.yaml", false, "", "info", 200), "--keep-running"});
  ASSERT_TRUE(sub.wait_for_server(bound(30s)));
  auto finished = [](const std::vector<transport::Status>& v) { return !v.empty() && v.back().exploration_finished; };
  ASSERT_TRUE(status.wait(finished, bound(90s))) << "no status with exploration_finished";
  const std::uint64_t final_points = status.items().back().dense_points;
  ASSERT_GT(final_points, 0u);
  ASSERT_TRUE(dense.wait([&](const auto& v) { return !v.empty() && v.back().size() == final_points; }, bound(30s)))
      << "the final cloud";
  // Two more status periods and one update period: nothing replaces the final cloud.
  const std::size_t seen = status.items().size();
  ASSERT_TRUE(status.wait([&](const auto& v) { return v.size() >= seen + 3; }, bound(10s)));
  const auto clouds = dense.items();
  EXPECT_GE(clouds.size(), 2u) << "a growing cloud before the final one";
  EXPECT_GE(before_finished.load(), 1);
  EXPECT_EQ(clouds.back().size(), final_points);
  server.send_signal(SIGTERM);
  EXPECT_EQ(server.wait(bound(30s)), std::optional<int>(0));
}

TEST_F(ServerE2e, FiniteRunPublishesTheCloudAndExitsZeroByItself) {
  Collector<PointCloud> dense;
  Collector<StampedPose> poses;
  transport::SlamSubscriber sub(options_, "e2e-finite");
  sub.on_dense_cloud([&](double, const PointCloud& c) { dense.push(c); });
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  ChildProcess server({QDSLAM_SERVER_EXE, "--config", write_config("finite.yaml", true, "  save_map_on_exit: true\n")});
  EXPECT_EQ(server.wait(bound(120s)), std::optional<int>(0));
  EXPECT_TRUE(dense.wait([](const auto& v) { return !v.empty() && !v.back().empty(); }, bound(10s)))
      << "the final dense cloud reaches the subscriber before the server exits";
  EXPECT_GE(poses.items().size(), 54u);
  EXPECT_TRUE(fs::exists(out_->str("out/map.qdmap")));
}

// The program with OpenIGTLink on beside DDS (18944 is free: the test runs in its own network
// namespace): a client on the OpenIGTLink library gets every pose the DDS subscriber gets, and the
// same final dense cloud.
TEST_F(ServerE2e, OpenIgtlinkClientGetsWhatDdsGets) {
  const std::string extra =
      "integrations:\n  openigtlink:\n    enabled: true\n    port: 18944\n"
      "    max_cloud_points: 0\n";
  const std::string config = write_config("igtl.yaml", true);
  std::ofstream(config, std::ios::app) << extra;
  ChildProcess server({QDSLAM_SERVER_EXE, "--config", config});
  // The server listens before it waits for the DDS subscriber, and capture starts only once that
  // subscriber exists: connecting first, the client misses nothing.
  server::IgtlLibraryClient igtl;
  const auto deadline = std::chrono::steady_clock::now() + bound(30s);
  bool connected = false;
  while (!(connected = igtl.connect(18944)) && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(50ms);
  ASSERT_TRUE(connected) << "the OpenIGTLink endpoint did not come up";
  Collector<PointCloud> dense;
  Collector<StampedPose> poses;
  transport::SlamSubscriber sub(options_, "e2e-igtl");
  sub.on_dense_cloud([&](double, const PointCloud& c) { dense.push(c); });
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  EXPECT_EQ(server.wait(bound(120s)), std::optional<int>(0));
  ASSERT_TRUE(dense.wait([](const auto& v) { return !v.empty() && !v.back().empty(); }, bound(10s)));
  const std::size_t cloud_points = dense.items().back().size();
  EXPECT_TRUE(igtl.wait_for([](const server::Received& r) { return r.closed; }, bound(10s)))
      << "the server closes the connection when it exits";
  const server::Received r = igtl.copy();
  EXPECT_GE(poses.items().size(), 54u);
  EXPECT_EQ(r.transforms.size(), poses.items().size()) << "every pose DDS delivered";
  ASSERT_TRUE(r.clouds.count("DenseCloud"));
  EXPECT_EQ(r.clouds.at("DenseCloud").points, static_cast<int>(cloud_points)) << "the same final cloud";
  EXPECT_EQ(r.crc_failures, 0);
}

// qdslam-record --mcap beside an in-process subscriber (the server waits for both): the MCAP file,
// read back by the independent reader (tests/mcap/validate.mjs), holds every pose the subscriber
// got, a /tf per pose, the keyframe path, both clouds and the status, under their ROS 2 types.
TEST_F(ServerE2e, McapRecordingHoldsWhatTheServerPublished) {
  std::string config_text;
  {
    std::ifstream in(write_config("mcap.yaml", true));
    config_text.assign(std::istreambuf_iterator<char>(in), {});
  }
  const auto at = config_text.find("wait_for_subscribers: 1");
  ASSERT_NE(at, std::string::npos);
  config_text.replace(at, std::string("wait_for_subscribers: 1").size(), "wait_for_subscribers: 2");
  const std::string config = out_->str("mcap2.yaml");
  std::ofstream(config) << config_text;
  const std::string file = out_->str("demo.mcap");
  ChildProcess rec({QDSLAM_RECORD_EXE, "--mcap", file, "--loopback", "--namespace", "e2e", "--domain",
                    std::to_string(options_.domain_id), "--until-final", "--duration", "150"});
  Collector<StampedPose> poses;
  Collector<PointCloud> dense;
  transport::SlamSubscriber sub(options_, "e2e-mcap");
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  sub.on_dense_cloud([&](double, const PointCloud& c) { dense.push(c); });
  ChildProcess server({QDSLAM_SERVER_EXE, "--config", config});
  EXPECT_EQ(server.wait(bound(120s)), std::optional<int>(0));
  ASSERT_TRUE(dense.wait([](const auto& v) { return !v.empty() && !v.back().empty(); }, bound(10s)));
  EXPECT_EQ(rec.wait(bound(30s)), std::optional<int>(0)) << "the recorder stops after the final dense cloud";

  const auto r = testing::run_program(
      "node", testing::quote(std::string(QDSLAM_SOURCE_DIR) + "/tests/mcap/validate.mjs") + " " + testing::quote(file));
  const auto brace = r.output.find('{');
  ASSERT_NE(brace, std::string::npos) << r.output;
  const auto j = nlohmann::json::parse(r.output.substr(brace));
  EXPECT_EQ(r.exit_code, 0) << j["errors"].dump(2);
  std::map<std::string, std::pair<std::string, int>> channels;
  for (const auto& c : j["channels"])
    channels[c["topic"].get<std::string>()] = {c["schema"].get<std::string>(), c["count"].get<int>()};
  EXPECT_GE(poses.items().size(), 54u);
  EXPECT_EQ(channels["/e2e/camera_pose"],
            std::make_pair(std::string("geometry_msgs/msg/PoseStamped"), static_cast<int>(poses.items().size())));
  EXPECT_EQ(channels["/tf"],
            std::make_pair(std::string("tf2_msgs/msg/TFMessage"), static_cast<int>(poses.items().size())));
  EXPECT_EQ(channels["/e2e/dense_cloud"], std::make_pair(std::string("sensor_msgs/msg/PointCloud2"), 1));
  EXPECT_EQ(channels["/e2e/keyframes"].first, "nav_msgs/msg/Path");
  EXPECT_GE(channels["/e2e/keyframes"].second, 1);
  EXPECT_EQ(channels["/e2e/sparse_map"].first, "sensor_msgs/msg/PointCloud2");
  EXPECT_EQ(channels["/e2e/status"].first, "qdslam_msgs/msg/Status");
  EXPECT_EQ(j["first"]["/e2e/dense_cloud"]["width"].get<std::size_t>(), dense.items().back().size());
}

// The browser view in Debian's headless Chromium (tests/viewer/browser_check.mjs, puppeteer-core)
// during a replay at 30 fps: the server listens before it waits for the DDS subscriber, so the
// page connects first and the sweep starts after. The drawn pixels of the canvas grow as the
// cloud grows, the state text follows the server's status to "exploration finished", the frame
// view shows tracked features, and a command button round-trips.
TEST_F(ServerE2e, BrowserViewDrawsTheGrowingCloudAndFollowsTheState) {
  // The whole sequence (90 frames) at half speed (6 s): the densifier, niced, shares the two cores
  // with Chromium's software WebGL, and growing clouds must come before the final one.
  std::string text;
  {
    std::ifstream in(write_config("viewer0.yaml", false, "", "info", 200));
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  const auto at = text.find("max_frames: 60");
  ASSERT_NE(at, std::string::npos);
  // Slower still under ThreadSanitizer, where tracking and densification run ten times slower.
  const double speed = std::max(0.05, 0.5 / static_cast<double>(test::kSanitizerSlowdown));
  text.replace(at, std::string("max_frames: 60").size(), "max_frames: 0\n  speed: " + std::to_string(speed));
  const std::string config = out_->str("viewer.yaml");
  std::ofstream(config) << text << "integrations:\n  viewer:\n    enabled: true\n    port: 18088\n";
  ChildProcess server({QDSLAM_SERVER_EXE, "--config", config, "--keep-running"});
  const std::string shot = out_->str("viewer.png");
  ChildProcess browser({QDSLAM_NODE_EXE, std::string(QDSLAM_SOURCE_DIR) + "/tests/viewer/browser_check.mjs", "--url",
                        "http://127.0.0.1:18088/", "--duration", std::to_string(bound(120s).count() / 1000), "--period",
                        "250", "--after-finished", "3", "--click", "get_config", "--screenshot", shot});
  const auto connected = browser.read_line(bound(60s));
  ASSERT_TRUE(connected) << "the page did not connect (is chromium installed? scripts/install-deps)";
  ASSERT_NE(connected->find("\"connected\""), std::string::npos) << *connected;
  Collector<transport::Status> status;
  transport::SlamSubscriber sub(options_, "e2e-viewer");  // the server starts the sweep now
  sub.on_status([&](const transport::Status& s) { status.push(s); });
  const auto last = browser.read_line(bound(150s));
  ASSERT_TRUE(last) << "no result from the browser";
  EXPECT_EQ(browser.wait(bound(30s)), std::optional<int>(0)) << *last;
  const auto r = nlohmann::json::parse(*last);
  EXPECT_TRUE(r["errors"].empty()) << r["errors"].dump();
  const auto& samples = r["samples"];
  ASSERT_GE(samples.size(), 4u);

  // Drawn pixels grow with the cloud: a later sample with more dense points has more pixels drawn.
  int first_cloud = -1;
  bool grew = false;
  std::set<int> dense_sizes;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const int n = samples[i]["dense_points_drawn"].get<int>();
    if (n > 0) dense_sizes.insert(n);
    if (n > 0 && first_cloud < 0) first_cloud = static_cast<int>(i);
    if (first_cloud >= 0 && n > samples[first_cloud]["dense_points_drawn"].get<int>() &&
        samples[i]["drawn_pixels"].get<int>() > samples[first_cloud]["drawn_pixels"].get<int>())
      grew = true;
  }
  ASSERT_GE(first_cloud, 0) << "no dense cloud drawn";
  EXPECT_GE(dense_sizes.size(), 2u) << "a growing cloud, then the final one";
  EXPECT_TRUE(grew) << samples.dump();
  EXPECT_GT(samples.back()["drawn_pixels"].get<int>(), 5 * samples.front()["drawn_pixels"].get<int>() + 1000);

  // The state text follows the server: tracking OK during the sweep, and at the end the state of
  // the server's last status, with the exploration finished.
  bool ok_seen = false, frames_with_features = false;
  for (const auto& s : samples) {
    ok_seen = ok_seen || s["state"] == "OK";
    frames_with_features = frames_with_features || (s["frames"].get<int>() > 0 && s["features"].get<int>() > 0);
  }
  EXPECT_TRUE(ok_seen);
  EXPECT_TRUE(frames_with_features) << "the current frame with its tracked features";
  EXPECT_TRUE(samples.back()["finished"].get<bool>());
  ASSERT_TRUE(status.wait([](const auto& v) { return !v.empty() && v.back().exploration_finished; }, bound(30s)));
  EXPECT_EQ(samples.back()["state"].get<std::string>(), status.items().back().tracking_state);
  EXPECT_EQ(samples.back()["dense_points_drawn"].get<std::uint64_t>(), status.items().back().dense_points)
      << "the final cloud, whole (it is under max_cloud_points)";
  ASSERT_TRUE(r["clicked"].is_object()) << "the get_config button";
  EXPECT_NE(r["clicked"]["reply"].get<std::string>().find("effective configuration"), std::string::npos)
      << r["clicked"].dump();
  EXPECT_TRUE(fs::file_size(shot) > 10000) << "a screenshot";
  server.send_signal(SIGTERM);
  EXPECT_EQ(server.wait(bound(30s)), std::optional<int>(0));
}

// qdslam-view on a folder the server wrote (the saved cloud) and on a missing folder.
TEST_F(ServerE2e, ViewerOfAnOfflineRunServesItsCloud) {
  ChildProcess missing({QDSLAM_VIEW_EXE, out_->str("nothing-here"), "--port", "18089", "--duration", "5"});
  EXPECT_EQ(missing.wait(bound(30s)), std::optional<int>(1));
  const std::string run = out_->str("run");
  fs::create_directories(run);
  PointCloud c;
  for (int i = 0; i < 5000; ++i)
    c.points.emplace_back(0.001f * static_cast<float>(i % 100), 0.001f * static_cast<float>(i / 100), 0.1f);
  write_ply(run + "/dense.ply", c);
  write_tum(run + "/keyframes.tum", {{0.0, SE3d::Identity()}, {1.0, SE3d::Identity()}});
  ChildProcess view({QDSLAM_VIEW_EXE, run, "--port", "18089", "--duration", std::to_string(bound(60s).count() / 1000)});
  const auto line = view.read_line(bound(30s));
  ASSERT_TRUE(line);
  EXPECT_NE(line->find("5000 dense points"), std::string::npos) << *line;
  const auto r = testing::run_program(
      QDSLAM_NODE_EXE, testing::quote(std::string(QDSLAM_SOURCE_DIR) + "/tests/viewer/browser_check.mjs") +
                           " --url http://127.0.0.1:18089/ --duration 20 --period 250 --after-finished 1");
  const auto brace = r.output.rfind("{\"samples\"");
  ASSERT_NE(brace, std::string::npos) << r.output;
  const auto j = nlohmann::json::parse(r.output.substr(brace));
  EXPECT_EQ(r.exit_code, 0) << j["errors"].dump();
  const auto& last = j["samples"].back();
  EXPECT_EQ(last["state"], "OFFLINE");
  EXPECT_EQ(last["dense_points_drawn"], 5000);
  EXPECT_EQ(last["keyframes"], 2);
  EXPECT_GT(last["drawn_pixels"].get<int>(), 100);
  view.send_signal(SIGTERM);
  EXPECT_EQ(view.wait(bound(30s)), std::optional<int>(0));
}

TEST_F(ServerE2e, SigtermMidRunStopsWithinABoundAndSaves) {
  Collector<StampedPose> poses;
  transport::SlamSubscriber sub(options_, "e2e-stop");
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  ChildProcess server({QDSLAM_SERVER_EXE, "--config", write_config("stop.yaml", true, "  save_map_on_exit: true\n")});
  ASSERT_TRUE(poses.wait([](const auto& v) { return v.size() >= 5; }, bound(60s))) << "tracking started";
  server.send_signal(SIGTERM);
  EXPECT_EQ(server.wait(bound(20s)), std::optional<int>(0));
  EXPECT_LT(poses.items().size(), 60u);
  EXPECT_NO_THROW(load_map(out_->str("out/map.qdmap")));
}

TEST_F(ServerE2e, ExitCodesAndConfigModes) {
  // --print-config and --check-config exit 0 without starting anything.
  const std::string good = write_config("good.yaml", true);
  {
    ChildProcess p({QDSLAM_SERVER_EXE, "--config", good, "--print-config"});
    const auto line = p.read_line(bound(20s));
    ASSERT_TRUE(line);
    EXPECT_NE(line->find("qdslam-server effective configuration"), std::string::npos);
    EXPECT_EQ(p.wait(bound(20s)), std::optional<int>(0));
  }
  {
    ChildProcess p({QDSLAM_SERVER_EXE, "--config", good, "--check-config"});
    const auto line = p.read_line(bound(30s));
    ASSERT_TRUE(line);
    EXPECT_NE(line->find("configuration OK"), std::string::npos) << *line;
    EXPECT_EQ(p.wait(bound(20s)), std::optional<int>(0));
  }
  {
    ChildProcess p({QDSLAM_SERVER_EXE, "--help"});
    EXPECT_EQ(p.wait(bound(20s)), std::optional<int>(0));
  }
  // 1: bad config (unknown key, out of range, missing file).
  const std::string bad = out_->str("bad.yaml");
  std::ofstream(bad) << "source: {path: /tmp, colour: red}\n";
  EXPECT_EQ(ChildProcess({QDSLAM_SERVER_EXE, "--config", bad}).wait(bound(20s)), std::optional<int>(1));
  std::ofstream(bad) << "transport: {domain_id: 999}\nsource: {path: /tmp}\n";
  EXPECT_EQ(ChildProcess({QDSLAM_SERVER_EXE, "--config", bad}).wait(bound(20s)), std::optional<int>(1));
  EXPECT_EQ(ChildProcess({QDSLAM_SERVER_EXE, "--config", out_->str("none.yaml")}).wait(bound(20s)),
            std::optional<int>(1));
  // 2: the camera is not there.
  CameraIntrinsics k;
  k.width = 1280;
  k.height = 720;
  k.fx = k.fy = 900;
  k.cx = 640;
  k.cy = 360;
  write_opencv_calibration(out_->str("calib.yaml"), k);
  const std::string v4l2 = out_->str("v4l2.yaml");
  std::ofstream(v4l2) << "source:\n  kind: v4l2\n  device: /dev/video99\n  calibration: " << out_->str("calib.yaml")
                      << "\ntransport: {loopback_only: true}\n";
  EXPECT_EQ(ChildProcess({QDSLAM_SERVER_EXE, "--config", v4l2}).wait(bound(20s)), std::optional<int>(2));
  EXPECT_EQ(ChildProcess({QDSLAM_SERVER_EXE, "--config", v4l2, "--check-config"}).wait(bound(20s)),
            std::optional<int>(2));
  const std::string lc = out_->str("libcamera.yaml");
  std::ofstream(lc) << "source:\n  kind: libcamera\n  calibration: " << out_->str("calib.yaml")
                    << "\ntransport: {loopback_only: true}\n";
  bool media_nodes = false;
  for (const auto& e : fs::directory_iterator("/dev"))
    if (e.path().filename().string().rfind("media", 0) == 0) media_nodes = true;
  if (!media_nodes) {  // no camera can exist: libcamera lists none and the server must say so
    EXPECT_EQ(ChildProcess({QDSLAM_SERVER_EXE, "--config", lc}).wait(bound(30s)), std::optional<int>(2));
  }
}

}  // namespace
}  // namespace qdslam
