// qdslam::client::NavClient and the client programs (qdslam-ctl, qdslam-echo, qdslam-record)
// against an in-process SlamPublisher, loopback only.
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <random>

#include "clients/nav_client.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "transport/bench/child_process.hpp"
#include "transport/inbox.hpp"

namespace qdslam::client {
namespace {

using namespace std::chrono_literals;
using transport::ChildProcess;
using transport::CommandReply;
using transport::DdsOptions;
using transport::SlamPublisher;

// How long a client program may take to acknowledge what the publisher wrote: the first waits also
// cover the rest of discovery between the two processes, which on a loaded machine (ctest -j2
// beside the SLAM tests) has taken over 10 s.
constexpr auto kAckTimeout = 30s;

DdsOptions loopback(const std::string& ns = "qdslam") {
  DdsOptions o;
  o.domain_id = qdslam::testing::test_domain();
  o.topic_namespace = ns;
  o.loopback_only = true;
  return o;
}

std::vector<std::string> program(const char* exe, const DdsOptions& o, std::vector<std::string> args) {
  std::vector<std::string> argv = {exe, "--loopback", "--domain", std::to_string(o.domain_id), "--namespace",
                                   o.topic_namespace};
  argv.insert(argv.end(), args.begin(), args.end());
  return argv;
}

// Reads the child's stdout to the end (bounded by its own timeout options).
std::vector<std::string> all_lines(ChildProcess& child) {
  std::vector<std::string> lines;
  while (auto l = child.read_line(30s)) lines.push_back(*l);
  return lines;
}

void answer_commands(SlamPublisher& pub) {
  pub.on_command([](const transport::Command& c) -> CommandReply {
    if (c.command == "save_map") throw IoError("cannot write '" + c.argument + "'");
    return {0, "", true, "done: " + c.command, c.command == "get_config" ? "tracking:\n  fps: 30\n" : ""};
  });
}

TEST(NavClient, LatestPoseCloudAndStatus) {
  SlamPublisher pub(loopback());
  NavClient nav(loopback(), "nav-test");
  EXPECT_FALSE(nav.latest_pose().has_value());
  EXPECT_EQ(nav.latest_dense_cloud(), nullptr);
  ASSERT_TRUE(nav.wait_for_server(10s));
  // Both sides must have matched before a volatile pose is written, or it reaches no reader.
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));

  SE3d T = SE3d::Identity();
  T.translation() = Eigen::Vector3d(4, 5, 6);
  pub.publish_pose({3.5, T});
  const auto first = nav.wait_for_pose(0, 10s);
  ASSERT_TRUE(first.has_value());
  EXPECT_EQ(first->sequence, 1u);
  EXPECT_DOUBLE_EQ(first->pose.timestamp, 3.5);
  EXPECT_TRUE(first->pose.T_w_c.isApprox(T));
  EXPECT_GE(first->age.count(), 0);
  ASSERT_TRUE(pub.wait_for_acknowledgments(5s));
  pub.publish_pose({4.5, T});
  const auto second = nav.wait_for_pose(first->sequence, 10s);
  ASSERT_TRUE(second.has_value());
  EXPECT_EQ(second->sequence, 2u);
  EXPECT_EQ(nav.latest_pose()->sequence, 2u);
  EXPECT_FALSE(nav.wait_for_pose(2, 50ms).has_value()) << "no third pose was published";

  PointCloud cloud;
  cloud.points = {{1, 2, 3}, {4, 5, 6}};
  pub.publish_dense_cloud(9.0, cloud);
  const auto c1 = nav.wait_for_dense_cloud(0, 10s);
  ASSERT_NE(c1, nullptr);
  EXPECT_EQ(c1->generation, 1u);
  EXPECT_EQ(c1->cloud.points, cloud.points);
  EXPECT_DOUBLE_EQ(c1->stamp, 9.0);
  EXPECT_EQ(nav.wait_for_dense_cloud(1, 50ms), nullptr);

  transport::Status st;
  st.tracking_state = "INITIALIZING";
  pub.publish_status(st);
  pub.publish_keyframes(1.0, {{1.0, T}});
  ASSERT_TRUE(pub.wait_for_acknowledgments(kAckTimeout));
  ASSERT_TRUE(nav.latest_status().has_value());
  EXPECT_EQ(nav.latest_status()->tracking_state, "INITIALIZING");
  ASSERT_EQ(nav.keyframes().size(), 1u);
}

TEST(NavClient, CommandOutcomes) {
  SlamPublisher pub(loopback());
  answer_commands(pub);
  NavClient nav(loopback());
  ASSERT_TRUE(nav.wait_for_server(10s));
  const auto ok = nav.command("get_config");
  EXPECT_EQ(ok.outcome, CommandOutcome::kOk);
  EXPECT_EQ(ok.reply.payload, "tracking:\n  fps: 30\n");
  const auto err = nav.command("save_map", "/read-only/map.bin");
  EXPECT_EQ(err.outcome, CommandOutcome::kError);
  EXPECT_NE(err.reply.message.find("/read-only/map.bin"), std::string::npos);
  NavClient lonely(loopback("nobody"));
  EXPECT_EQ(lonely.command("reset", "", 300ms).outcome, CommandOutcome::kTimeout);
}

TEST(ClientPrograms, CtlExitCodes) {
  SlamPublisher pub(loopback());
  answer_commands(pub);
  const DdsOptions o = loopback();
  {
    ChildProcess ctl(program(QDSLAM_CTL_EXE, o, {"get_config", "--timeout", "20"}));
    const auto out = all_lines(ctl);
    EXPECT_EQ(ctl.wait(30s), std::optional<int>(0));
    ASSERT_GE(out.size(), 2u);
    EXPECT_EQ(out[0], "done: get_config");
    EXPECT_EQ(out[1], "tracking:");
  }
  {
    ChildProcess ctl(program(QDSLAM_CTL_EXE, o, {"save_map", "/read-only/x", "--timeout", "20"}));
    EXPECT_EQ(ctl.wait(30s), std::optional<int>(1)) << "error reply";
  }
  {
    ChildProcess ctl(program(QDSLAM_CTL_EXE, loopback("nobody"), {"reset", "--timeout", "0.5"}));
    EXPECT_EQ(ctl.wait(30s), std::optional<int>(2)) << "no server";
  }
  {
    ChildProcess ctl(program(QDSLAM_CTL_EXE, o, {"self_destruct"}));
    const auto code = ctl.wait(30s);
    ASSERT_TRUE(code.has_value());
    EXPECT_NE(*code, 0) << "unknown command is a usage error";
    EXPECT_NE(*code, 2);
  }
}

TEST(ClientPrograms, EchoPrintsCountPosesAndTimesOut) {
  SlamPublisher pub(loopback());
  const DdsOptions o = loopback();
  ChildProcess echo(program(QDSLAM_ECHO_EXE, o, {"--topic", "pose", "--count", "3", "--timeout", "30", "--json"}));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 20s));
  for (int i = 0; i < 3; ++i) {
    SE3d T = SE3d::Identity();
    T.translation() = Eigen::Vector3d(i, 0, 0);
    pub.publish_pose({1.0 + i, T});
    // The echo exits as soon as it has the third pose, possibly before it acknowledges it; the
    // writer would then wait for the reader's lease to run out. Its output says what arrived.
    if (i < 2) {
      ASSERT_TRUE(pub.wait_for_acknowledgments(kAckTimeout));
    }
  }
  const auto lines = all_lines(echo);
  EXPECT_EQ(echo.wait(30s), std::optional<int>(0));
  ASSERT_EQ(lines.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const auto j = nlohmann::json::parse(lines[static_cast<std::size_t>(i)]);
    EXPECT_EQ(j["topic"], "camera_pose");
    EXPECT_DOUBLE_EQ(j["stamp"].get<double>(), 1.0 + i);
    EXPECT_DOUBLE_EQ(j["position"][0].get<double>(), i);
  }

  ChildProcess nothing(program(QDSLAM_ECHO_EXE, loopback("nobody"), {"--count", "1", "--timeout", "0.5"}));
  EXPECT_EQ(nothing.wait(30s), std::optional<int>(2));
}

TEST(ClientPrograms, RecordWritesTrajectoryAndClouds) {
  std::random_device rd;
  const auto dir = std::filesystem::temp_directory_path() / ("qdslam_record_" + std::to_string(rd()));
  SlamPublisher pub(loopback());
  const DdsOptions o = loopback();
  ChildProcess rec(program(QDSLAM_RECORD_EXE, o, {"--output", dir.string(), "--max-clouds", "1", "--duration", "60"}));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 20s));
  Trajectory sent;
  for (int i = 0; i < 10; ++i) {
    SE3d T = SE3d::Identity();
    T.linear() = Eigen::AngleAxisd(0.1 * i, Eigen::Vector3d::UnitY()).toRotationMatrix();
    T.translation() = Eigen::Vector3d(0.5 * i, -1.0, 2.0);
    sent.push_back({10.0 + 0.1 * i, T});
    pub.publish_pose(sent.back());
    ASSERT_TRUE(pub.wait_for_acknowledgments(kAckTimeout));
  }
  pub.publish_keyframes(11.0, {sent[0], sent[5]});
  PointCloud cloud;
  for (int i = 0; i < 500; ++i) {
    cloud.points.emplace_back(static_cast<float>(i), 1.0f, 2.0f);
    cloud.colors.push_back({static_cast<std::uint8_t>(i % 256), 0, 255});
  }
  ASSERT_TRUE(pub.wait_for_acknowledgments(kAckTimeout));
  pub.publish_dense_cloud(12.0, cloud);
  EXPECT_EQ(rec.wait(60s), std::optional<int>(0));

  const Trajectory got = read_tum((dir / "trajectory.tum").string());
  ASSERT_EQ(got.size(), sent.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_NEAR(got[i].timestamp, sent[i].timestamp, 1e-6);
    EXPECT_TRUE(got[i].T_w_c.isApprox(sent[i].T_w_c, 1e-9));
  }
  EXPECT_EQ(read_tum((dir / "keyframes.tum").string()).size(), 2u);
  const PointCloud ply = read_ply_cloud((dir / "dense_cloud_0001.ply").string());
  EXPECT_EQ(ply.points, cloud.points);
  EXPECT_EQ(ply.colors, cloud.colors);
  std::filesystem::remove_all(dir);
}

// --mcap alone: one MCAP file that an independent reader (tests/mcap/validate.mjs: @mcap/core and
// Foxglove's ROS 2 CDR decoder) reads back with every topic the server published.
TEST(ClientPrograms, RecordWritesAnMcapFileOfRos2Messages) {
  std::random_device rd;
  const auto dir = std::filesystem::temp_directory_path() / ("qdslam_record_mcap_" + std::to_string(rd()));
  std::filesystem::create_directories(dir);
  const std::string file = (dir / "session.mcap").string();
  SlamPublisher pub(loopback());
  ChildProcess rec(program(QDSLAM_RECORD_EXE, loopback(), {"--mcap", file, "--max-clouds", "1", "--duration", "60"}));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 20s));
  for (int i = 0; i < 10; ++i) {
    SE3d T = SE3d::Identity();
    T.translation() = Eigen::Vector3d(0.5 * i, -1.0, 2.0);
    pub.publish_pose({10.0 + 0.1 * i, T});
    ASSERT_TRUE(pub.wait_for_acknowledgments(kAckTimeout));
  }
  pub.publish_keyframes(11.0, {{10.0, SE3d::Identity()}});
  transport::Status st;
  st.stamp = 11.5;
  st.tracking_state = "OK";
  st.dense_agreement = 0.75;
  pub.publish_status(st);
  PointCloud cloud;
  for (int i = 0; i < 500; ++i) cloud.points.emplace_back(static_cast<float>(i), 1.0f, 2.0f);
  ASSERT_TRUE(pub.wait_for_acknowledgments(kAckTimeout));
  pub.publish_dense_cloud(12.0, cloud);
  EXPECT_EQ(rec.wait(60s), std::optional<int>(0));

  const std::string validator = std::string(QDSLAM_SOURCE_DIR) + "/tests/mcap/validate.mjs";
  const std::string cmd = "node '" + validator + "' '" + file + "' 2>&1";
  std::string out;
  if (FILE* pipe = popen(cmd.c_str(), "r")) {
    char buf[4096];
    std::size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, pipe)) > 0) out.append(buf, n);
    EXPECT_EQ(pclose(pipe), 0) << out;
  }
  const auto brace = out.find('{');
  ASSERT_NE(brace, std::string::npos) << "no report from the validator (npm ci --prefix tests/mcap?):\n" << out;
  const auto j = nlohmann::json::parse(out.substr(brace));
  EXPECT_TRUE(j["ok"].get<bool>()) << j["errors"].dump(2);
  std::map<std::string, int> counts;
  for (const auto& c : j["channels"]) counts[c["topic"].get<std::string>()] = c["count"].get<int>();
  EXPECT_EQ(counts["/qdslam/camera_pose"], 10);
  EXPECT_EQ(counts["/tf"], 10);
  EXPECT_EQ(counts["/qdslam/keyframes"], 1);
  EXPECT_EQ(counts["/qdslam/dense_cloud"], 1);
  EXPECT_GE(counts["/qdslam/status"], 1);
  EXPECT_EQ(j["first"]["/qdslam/dense_cloud"]["width"], 500);
  EXPECT_DOUBLE_EQ(j["first"]["/qdslam/camera_pose"]["pose"]["position"]["y"].get<double>(), -1.0);
  std::filesystem::remove_all(dir);
}

TEST(ClientPrograms, NavExampleFinishesAndFetchesTheDenseCloud) {
  SlamPublisher pub(loopback());
  PointCloud cloud;
  cloud.points = {{-1, -2, -3}, {10, 20, 30}, {0, 0, 0}};
  pub.on_command([&](const transport::Command& c) -> CommandReply {
    if (c.command == "finish_exploration") pub.publish_dense_cloud(20.0, cloud);
    return {0, "", true, "ok", ""};
  });
  pub.publish_pose({1.0, SE3d::Identity()});
  ChildProcess nav(program(QDSLAM_NAV_EXAMPLE_EXE, loopback(), {"--seconds", "0.3", "--finish"}));
  const auto lines = all_lines(nav);
  EXPECT_EQ(nav.wait(30s), std::optional<int>(0));
  ASSERT_FALSE(lines.empty());
  EXPECT_EQ(lines.back(), "dense cloud: 3 points, bbox [-1.0 -2.0 -3.0]..[10.0 20.0 30.0]");
}

}  // namespace
}  // namespace qdslam::client
