// SlamPublisher and SlamSubscriber in different processes (qdslam_dds_peer), loopback only:
// every topic and a command across the process boundary, and a SIGSTOPped subscriber process
// that must not block publish_pose.
#include <gtest/gtest.h>

#include <csignal>

#include "transport/bench/child_process.hpp"
#include "transport/inbox.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::transport {
namespace {

using qdslam::testing::Inbox;
using namespace std::chrono_literals;

DdsOptions loopback() {
  DdsOptions o;
  o.domain_id = qdslam::testing::test_domain();
  o.loopback_only = true;
  return o;
}

TEST(TransportTwoProcess, SubscriberReceivesEveryTopicFromServerProcess) {
  const DdsOptions o = loopback();
  ChildProcess server({QDSLAM_DDS_PEER, "server", "--domain", std::to_string(o.domain_id), "--timeout", "20"});
  ASSERT_EQ(server.read_line(20s), std::optional<std::string>("ready"));

  SlamSubscriber sub(o, "two-process");
  Inbox<StampedPose> poses;
  Inbox<PointCloud> dense, sparse;
  Inbox<Trajectory> keyframes;
  Inbox<Status> status;
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  sub.on_dense_cloud([&](double, const PointCloud& c) { dense.push(c); });
  sub.on_sparse_map([&](double, const PointCloud& c) { sparse.push(c); });
  sub.on_keyframes([&](double, const Trajectory& k) { keyframes.push(k); });
  sub.on_status([&](const Status& s) { status.push(s); });
  ASSERT_TRUE(sub.wait_for_server(10s));

  ASSERT_TRUE(poses.wait_for(20));
  const auto p = poses.items();
  for (std::size_t i = 1; i < p.size(); ++i) EXPECT_GT(p[i].timestamp, p[i - 1].timestamp) << "in order";
  ASSERT_TRUE(dense.wait_for(1));
  const PointCloud d = dense.items().front();
  ASSERT_EQ(d.size(), 50000u);
  EXPECT_EQ(d.points[49999], Eigen::Vector3f(49999.0f, 99998.0f, -49999.0f));
  EXPECT_TRUE(d.has_normals());
  ASSERT_NE(d.scalar("confidence"), nullptr);
  EXPECT_EQ(d.colors[300], (Rgb{static_cast<std::uint8_t>(300 % 251), 7, 9}));
  ASSERT_TRUE(sparse.wait_for(1));
  EXPECT_EQ(sparse.items().front().size(), 1000u);
  ASSERT_TRUE(keyframes.wait_for(1));
  ASSERT_EQ(keyframes.items().front().size(), 2u);
  EXPECT_DOUBLE_EQ(keyframes.items().front()[1].T_w_c.translation().z(), 3.0);
  ASSERT_TRUE(status.wait_for(1));
  EXPECT_EQ(status.items().back().tracking_state, "OK");

  const auto reply = sub.call("finish_exploration", "now", 10s);
  ASSERT_TRUE(reply.has_value());
  EXPECT_TRUE(reply->ok);
  EXPECT_EQ(reply->message, "peer did finish_exploration");
  EXPECT_EQ(reply->payload, "now");
  EXPECT_EQ(reply->client_id, "two-process");
  EXPECT_EQ(server.wait(10s), std::optional<int>(0));
}

TEST(TransportTwoProcess, StoppedSubscriberProcessDoesNotBlockPublishPose) {
  const DdsOptions o = loopback();
  SlamPublisher pub(o);
  ChildProcess sub({QDSLAM_DDS_PEER, "subscriber", "--domain", std::to_string(o.domain_id), "--timeout", "30"});
  ASSERT_EQ(sub.read_line(20s), std::optional<std::string>("ready"));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  pub.publish_pose({0.5, SE3d::Identity()});
  ASSERT_EQ(sub.read_line(10s), std::optional<std::string>("pose 0.5"));

  // A stopped process keeps its sockets and shared-memory ports but never reads or acknowledges.
  sub.send_signal(SIGSTOP);
  PointCloud big;
  big.points.assign(300000, Eigen::Vector3f(1, 2, 3));
  for (int i = 0; i < 3; ++i) pub.publish_dense_cloud(i, big);
  for (int i = 1; i <= 3000; ++i) pub.publish_pose({1.0 + i * 0.001, SE3d::Identity()});
  // Reaching this line is the assertion: every publish_pose returned with the reader stopped.
  SUCCEED();
  sub.send_signal(SIGKILL);
  EXPECT_TRUE(sub.wait(10s).has_value());
}

}  // namespace
}  // namespace qdslam::transport
