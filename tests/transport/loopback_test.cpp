// SlamPublisher -> SlamSubscriber in one process over the loopback-only transport: every topic,
// commands (ids, errors, resends), transient-local late joiners, a stalled subscriber, profiles.
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <limits>
#include <future>
#include <thread>

#include "core/base/error.hpp"
#include "transport/inbox.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::transport {
namespace {

using qdslam::testing::Inbox;
using namespace std::chrono_literals;

DdsOptions loopback(const std::string& ns = "qdslam") {
  DdsOptions o;
  o.domain_id = qdslam::testing::test_domain();
  o.topic_namespace = ns;
  o.loopback_only = true;
  return o;
}

SE3d make_pose(double a, const Eigen::Vector3d& t) {
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(a, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).toRotationMatrix();
  T.translation() = t;
  return T;
}

PointCloud make_cloud(std::size_t n, bool dense) {
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c.points.emplace_back(f * 0.5f, -f, 3.0f + f * 0.25f);
    c.colors.push_back({static_cast<std::uint8_t>(i % 256), static_cast<std::uint8_t>((i * 7) % 256), 200});
    if (dense) c.normals.push_back(Eigen::Vector3f(0.f, 0.6f, 0.8f));
  }
  if (dense) {
    ScalarField conf{"confidence", {}};
    for (std::size_t i = 0; i < n; ++i) conf.values.push_back(0.01f * static_cast<float>(i));
    c.scalars.push_back(conf);
  }
  return c;
}

void expect_same_cloud(const PointCloud& a, const PointCloud& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.has_normals(), b.has_normals());
  ASSERT_EQ(a.has_colors(), b.has_colors());
  ASSERT_EQ(a.scalars.size(), b.scalars.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a.points[i], b.points[i]);
    if (a.has_colors()) {
      EXPECT_EQ(a.colors[i], b.colors[i]);
    }
    if (a.has_normals()) {
      EXPECT_EQ(a.normals[i], b.normals[i]);
    }
  }
  for (std::size_t k = 0; k < a.scalars.size(); ++k) {
    EXPECT_EQ(a.scalars[k].name, b.scalars[k].name);
    EXPECT_EQ(a.scalars[k].values, b.scalars[k].values);
  }
}

TEST(TransportLoopback, EveryTopicRoundTrips) {
  SlamPublisher pub(loopback());
  // The inboxes outlive the subscriber: its DDS threads call into them until it is destroyed.
  Inbox<StampedPose> poses;
  Inbox<std::pair<double, Trajectory>> keyframes;
  Inbox<std::pair<double, PointCloud>> sparse, dense;
  Inbox<Status> statuses;
  SlamSubscriber sub(loopback());
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  sub.on_keyframes([&](double t, const Trajectory& k) { keyframes.push({t, k}); });
  sub.on_sparse_map([&](double t, const PointCloud& c) { sparse.push({t, c}); });
  sub.on_dense_cloud([&](double t, const PointCloud& c) { dense.push({t, c}); });
  sub.on_status([&](const Status& s) { statuses.push(s); });
  ASSERT_TRUE(sub.wait_for_server(10s));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  EXPECT_EQ(pub.pose_subscribers(), 1u);
  EXPECT_EQ(pub.cloud_subscribers(), 1u);

  const StampedPose pose{12.345678, make_pose(0.7, {1.5, -2.0, 30.25})};
  pub.publish_pose(pose);
  const Trajectory kfs = {{1.0, make_pose(0.1, {0, 0, 0})}, {2.5, make_pose(0.2, {1, 2, 3})}};
  pub.publish_keyframes(2.5, kfs);
  const PointCloud sparse_cloud = make_cloud(500, false);
  const PointCloud dense_cloud = make_cloud(20000, true);
  pub.publish_sparse_map(3.0, sparse_cloud);
  pub.publish_dense_cloud(4.0, dense_cloud);
  Status st;
  st.stamp = 5.5;
  st.tracking_state = "OK";
  st.tracking_reason = "tracking 312 points";
  st.fps = 29.5;
  st.stages.push_back({"tracking", 8.5, 14.25, 1, 4, 1000, 3});
  st.keyframes = 17;
  st.sparse_points = 4321;
  st.dense_points = 20000;
  st.source_state = "ok";
  st.source_message = "video.mp4";
  st.exploration_finished = true;
  st.dense_agreement = 0.875;
  st.dense_median_relative = 0.004;
  st.dense_coverage = 0.625;
  st.map_id = 5000000000ull;  // beyond 32 bits
  st.maps = 3;
  st.maps_in_atlas = 1;
  st.maps_merged = 1;
  st.loops_closed = 2;
  pub.publish_status(st);

  ASSERT_TRUE(poses.wait_for(1));
  const StampedPose got = poses.items().front();
  EXPECT_NEAR(got.timestamp, pose.timestamp, 1e-9);
  EXPECT_TRUE(got.T_w_c.isApprox(pose.T_w_c, 1e-12));

  ASSERT_TRUE(keyframes.wait_for(1));
  const auto [kt, kf] = keyframes.items().front();
  EXPECT_DOUBLE_EQ(kt, 2.5);
  ASSERT_EQ(kf.size(), 2u);
  EXPECT_DOUBLE_EQ(kf[1].timestamp, 2.5);
  EXPECT_TRUE(kf[1].T_w_c.isApprox(kfs[1].T_w_c, 1e-12));

  ASSERT_TRUE(sparse.wait_for(1));
  EXPECT_DOUBLE_EQ(sparse.items().front().first, 3.0);
  expect_same_cloud(sparse_cloud, sparse.items().front().second);
  ASSERT_TRUE(dense.wait_for(1));
  EXPECT_DOUBLE_EQ(dense.items().front().first, 4.0);
  expect_same_cloud(dense_cloud, dense.items().front().second);

  ASSERT_TRUE(statuses.wait_for(1));
  const Status s = statuses.items().back();
  EXPECT_NEAR(s.stamp, 5.5, 1e-9);
  EXPECT_EQ(s.tracking_state, "OK");
  EXPECT_EQ(s.tracking_reason, st.tracking_reason);
  EXPECT_DOUBLE_EQ(s.fps, 29.5);
  ASSERT_EQ(s.stages.size(), 1u);
  EXPECT_EQ(s.stages[0].name, "tracking");
  EXPECT_DOUBLE_EQ(s.stages[0].latency_p99_ms, 14.25);
  EXPECT_EQ(s.stages[0].queue_capacity, 4u);
  EXPECT_EQ(s.stages[0].dropped, 3u);
  EXPECT_EQ(s.keyframes, 17u);
  EXPECT_EQ(s.sparse_points, 4321u);
  EXPECT_EQ(s.dense_points, 20000u);
  EXPECT_EQ(s.source_message, "video.mp4");
  EXPECT_TRUE(s.exploration_finished);
  EXPECT_DOUBLE_EQ(s.dense_agreement, 0.875);
  EXPECT_DOUBLE_EQ(s.dense_median_relative, 0.004);
  EXPECT_DOUBLE_EQ(s.dense_coverage, 0.625);
  EXPECT_EQ(s.map_id, 5000000000ull);
  EXPECT_EQ(s.maps, 3u);
  EXPECT_EQ(s.maps_in_atlas, 1u);
  EXPECT_EQ(s.maps_merged, 1u);
  EXPECT_EQ(s.loops_closed, 2u);
}

TEST(TransportLoopback, NamespacesDoNotMix) {
  SlamPublisher pub(loopback("left"));
  Inbox<StampedPose> got_other, got_same;
  SlamSubscriber other(loopback("right"));
  SlamSubscriber same(loopback("left"));
  other.on_pose([&](const StampedPose& p) { got_other.push(p); });
  same.on_pose([&](const StampedPose& p) { got_same.push(p); });
  ASSERT_TRUE(same.wait_for_server(10s));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  pub.publish_pose({1.0, SE3d::Identity()});
  ASSERT_TRUE(got_same.wait_for(1));
  ASSERT_TRUE(pub.wait_for_acknowledgments(5s));
  EXPECT_EQ(got_other.size(), 0u);
  EXPECT_FALSE(other.wait_for_server(200ms));
}

TEST(TransportLoopback, CommandRoundTripCarriesIds) {
  SlamPublisher pub(loopback());
  std::atomic<int> calls{0};
  pub.on_command([&](const Command& c) {
    ++calls;
    CommandReply r;
    r.ok = true;
    r.message = "did " + c.command;
    r.payload = c.argument;
    r.request_id = 999999;  // the publisher overwrites ids with the request's
    r.client_id = "someone else";
    return r;
  });
  SlamSubscriber sub(loopback(), "nav-1");
  SlamSubscriber sub2(loopback(), "nav-2");
  EXPECT_EQ(sub.client_id(), "nav-1");
  ASSERT_TRUE(sub.wait_for_server(10s));
  ASSERT_TRUE(sub2.wait_for_server(10s));

  const auto r1 = sub.call("save_map", "/tmp/map.bin", 10s);
  ASSERT_TRUE(r1.has_value());
  EXPECT_TRUE(r1->ok);
  EXPECT_EQ(r1->message, "did save_map");
  EXPECT_EQ(r1->payload, "/tmp/map.bin");
  EXPECT_EQ(r1->client_id, "nav-1");
  const auto r2 = sub.call("get_config", "", 10s);
  ASSERT_TRUE(r2.has_value());
  EXPECT_EQ(r2->request_id, r1->request_id + 1);
  EXPECT_EQ(r2->message, "did get_config");
  // Concurrent callers from two clients each get their own reply.
  auto f1 = std::async(std::launch::async, [&] { return sub.call("set_matcher", "ncc", 10s); });
  auto f2 = std::async(std::launch::async, [&] { return sub2.call("set_denoiser", "mls", 10s); });
  const auto a = f1.get(), b = f2.get();
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->payload, "ncc");
  EXPECT_EQ(a->client_id, "nav-1");
  EXPECT_EQ(b->payload, "mls");
  EXPECT_EQ(b->client_id, "nav-2");
  EXPECT_EQ(calls.load(), 4);
}

TEST(TransportLoopback, BadCommandsGetErrorReplies) {
  SlamPublisher pub(loopback());
  std::atomic<int> calls{0};
  pub.on_command([&](const Command& c) -> CommandReply {
    ++calls;
    if (c.command == "save_cloud") throw IoError("cannot write '" + c.argument + "'");
    return {0, "", true, "ok", ""};
  });
  SlamSubscriber sub(loopback());
  ASSERT_TRUE(sub.wait_for_server(10s));

  const auto unknown = sub.call("explode", "", 10s);
  ASSERT_TRUE(unknown.has_value());
  EXPECT_FALSE(unknown->ok);
  EXPECT_NE(unknown->message.find("unknown command 'explode'"), std::string::npos) << unknown->message;
  EXPECT_NE(unknown->message.find("finish_exploration"), std::string::npos) << "lists the known commands";

  const auto empty = sub.call("", "", 10s);
  ASSERT_TRUE(empty.has_value());
  EXPECT_FALSE(empty->ok);
  EXPECT_NE(empty->message.find("empty command"), std::string::npos) << empty->message;

  const auto thrown = sub.call("save_cloud", "/nonexistent/x.ply", 10s);
  ASSERT_TRUE(thrown.has_value());
  EXPECT_FALSE(thrown->ok);
  EXPECT_NE(thrown->message.find("/nonexistent/x.ply"), std::string::npos) << thrown->message;
  EXPECT_EQ(calls.load(), 1) << "malformed commands never reach the handler";
}

TEST(TransportLoopback, CommandWithoutHandlerIsAnError) {
  SlamPublisher pub(loopback());
  SlamSubscriber sub(loopback());
  ASSERT_TRUE(sub.wait_for_server(10s));
  const auto r = sub.call("reset", "", 10s);
  ASSERT_TRUE(r.has_value());
  EXPECT_FALSE(r->ok);
  EXPECT_NE(r->message.find("no command handler"), std::string::npos);
}

TEST(TransportLoopback, CallWithoutServerTimesOut) {
  SlamSubscriber sub(loopback("nobody_here"));
  EXPECT_FALSE(sub.call("reset", "", 300ms).has_value());
  EXPECT_FALSE(sub.wait_for_server(100ms));
}

TEST(TransportLoopback, SlowCommandIsNotExecutedTwice) {
  // The handler outlasts the client's resend interval (500 ms): the resend must be recognised.
  SlamPublisher pub(loopback());
  std::atomic<int> calls{0};
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  pub.on_command([&](const Command&) {
    ++calls;
    released.wait_for(1200ms);
    return CommandReply{0, "", true, "slow done", ""};
  });
  SlamSubscriber sub(loopback());
  ASSERT_TRUE(sub.wait_for_server(10s));
  const auto r = sub.call("finish_exploration", "", 10s);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->message, "slow done");
  EXPECT_EQ(calls.load(), 1);
}

TEST(TransportLoopback, LateJoinerGetsTransientLocalCloudAndStatus) {
  SlamPublisher pub(loopback());
  const PointCloud cloud = make_cloud(3000, true);
  pub.publish_dense_cloud(7.0, cloud);
  pub.publish_sparse_map(6.0, make_cloud(100, false));
  Status st;
  st.tracking_state = "LOST";
  pub.publish_status(st);
  pub.publish_keyframes(1.0, {{1.0, SE3d::Identity()}});
  ASSERT_TRUE(pub.wait_for_acknowledgments(5s));  // written (no reader yet: nothing to acknowledge)

  Inbox<std::pair<double, PointCloud>> dense, sparse;
  Inbox<Status> status;
  Inbox<double> keyframes;
  SlamSubscriber late(loopback());
  ASSERT_TRUE(late.wait_for_server(10s));
  late.on_dense_cloud([&](double t, const PointCloud& c) { dense.push({t, c}); });
  late.on_sparse_map([&](double t, const PointCloud& c) { sparse.push({t, c}); });
  late.on_status([&](const Status& s) { status.push(s); });
  late.on_keyframes([&](double t, const Trajectory&) { keyframes.push(t); });
  ASSERT_TRUE(dense.wait_for(1));
  EXPECT_DOUBLE_EQ(dense.items().front().first, 7.0);
  expect_same_cloud(cloud, dense.items().front().second);
  ASSERT_TRUE(sparse.wait_for(1));
  EXPECT_EQ(sparse.items().front().second.size(), 100u);
  ASSERT_TRUE(status.wait_for(1));
  EXPECT_EQ(status.items().front().tracking_state, "LOST");
  ASSERT_TRUE(keyframes.wait_for(1));
}

TEST(TransportLoopback, StalledSubscriberDoesNotBlockPublishPose) {
  SlamPublisher pub(loopback());
  std::promise<void> unblock;
  std::shared_future<void> unblocked = unblock.get_future().share();
  Inbox<int> entered;
  SlamSubscriber stalled(loopback());
  // The subscriber's DDS thread is held inside its first callbacks: it stops taking samples and
  // acknowledging, like a hung navigation client.
  stalled.on_pose([&](const StampedPose&) {
    entered.push(1);
    unblocked.wait_for(30s);
  });
  stalled.on_dense_cloud([&](double, const PointCloud&) { unblocked.wait_for(30s); });
  ASSERT_TRUE(stalled.wait_for_server(10s));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  pub.publish_pose({0.0, SE3d::Identity()});
  ASSERT_TRUE(entered.wait_for(1));

  const PointCloud big = make_cloud(200000, true);
  for (int i = 0; i < 5; ++i) pub.publish_dense_cloud(i, big);
  for (int i = 1; i <= 3000; ++i) pub.publish_pose({i * 0.001, make_pose(i * 1e-3, {0, 0, 1})});
  // Reaching this line is the assertion: 3000 publish_pose calls returned with the reader stalled.
  SUCCEED();
  unblock.set_value();
}

// Poses posted faster than the pose thread writes them (a burst after the tracking thread got the
// CPU back) are queued, not thinned: the subscriber gets every one, in order.
TEST(TransportLoopback, BurstOfPosesArrivesWhole) {
  SlamPublisher pub(loopback());
  Inbox<double> stamps;
  SlamSubscriber sub(loopback());
  sub.on_pose([&](const StampedPose& p) { stamps.push(p.timestamp); });
  ASSERT_TRUE(sub.wait_for_server(10s));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  constexpr int kBurst = 50;
  for (int i = 1; i <= kBurst; ++i) pub.publish_pose({i * 0.01, make_pose(i * 1e-3, {0, 0, 1})});
  ASSERT_TRUE(stamps.wait_for(kBurst)) << stamps.size() << " of " << kBurst << " poses arrived";
  const auto got = stamps.items();
  for (int i = 0; i < kBurst; ++i) EXPECT_DOUBLE_EQ(got[static_cast<std::size_t>(i)], (i + 1) * 0.01);
  EXPECT_EQ(pub.replaced_samples(), 0u);
}

TEST(TransportLoopback, BadStampsAreTheCallersInputError) {
  SlamPublisher pub(loopback());
  EXPECT_THROW(pub.publish_pose({-1.0, SE3d::Identity()}), InputError);
  EXPECT_THROW(pub.publish_pose({std::nan(""), SE3d::Identity()}), InputError);
  EXPECT_THROW(pub.publish_dense_cloud(-2.0, PointCloud{}), InputError);
  EXPECT_THROW(pub.publish_keyframes(1.0, {{-1.0, SE3d::Identity()}}), InputError);
  Status s;
  s.stamp = std::numeric_limits<double>::infinity();
  EXPECT_THROW(pub.publish_status(s), InputError);
  EXPECT_THROW(pub.publish_sparse_map(1.0, std::shared_ptr<const PointCloud>()), InputError);
}

TEST(TransportLoopback, ProfileFileAndParticipantProfile) {
  DdsOptions o = loopback();
  o.loopback_only = false;
  o.profile_file = std::string(QDSLAM_SOURCE_DIR) + "/transport/profiles/loopback.xml";
  o.participant_profile = "qdslam_loopback";
  SlamPublisher pub(o);
  SlamSubscriber sub(o);
  Inbox<StampedPose> poses;
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  ASSERT_TRUE(sub.wait_for_server(10s));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  pub.publish_pose({2.0, SE3d::Identity()});
  ASSERT_TRUE(poses.wait_for(1));
}

TEST(TransportLoopback, ShippedDeploymentProfilesLoad) {
  // The OR-network profile names example addresses: check it parses and both profiles exist;
  // the single-host profile is also used for a real round trip (it stays on 127.0.0.1).
  DdsOptions o = loopback();
  o.loopback_only = false;
  o.profile_file = std::string(QDSLAM_SOURCE_DIR) + "/transport/profiles/qdslam_profiles.xml";
  o.participant_profile = "qdslam_single_host";
  SlamPublisher pub(o);
  SlamSubscriber sub(o);
  Inbox<StampedPose> poses;
  sub.on_pose([&](const StampedPose& p) { poses.push(p); });
  ASSERT_TRUE(sub.wait_for_server(10s));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));
  pub.publish_pose({3.0, SE3d::Identity()});
  ASSERT_TRUE(poses.wait_for(1));
  auto* factory = eprosima::fastdds::dds::DomainParticipantFactory::get_instance();
  eprosima::fastdds::dds::DomainParticipantQos qos;
  EXPECT_EQ(factory->get_participant_qos_from_profile("qdslam_or_network", qos),
            eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK);
  EXPECT_FALSE(qos.transport().use_builtin_transports);
  EXPECT_EQ(qos.transport().user_transports.size(), 2u);
}

TEST(TransportLoopback, MissingProfileIsAConfigError) {
  DdsOptions o = loopback();
  o.profile_file = std::string(QDSLAM_SOURCE_DIR) + "/transport/profiles/loopback.xml";
  o.participant_profile = "no_such_profile";
  try {
    SlamPublisher pub(o);
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_profile"), std::string::npos) << e.what();
  }
  o.profile_file = "/nonexistent/profiles.xml";
  try {
    SlamSubscriber sub(o);
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/profiles.xml"), std::string::npos) << e.what();
  }
}

TEST(TransportLoopback, BadOptionsAreConfigErrors) {
  DdsOptions o = loopback();
  o.domain_id = 500;
  EXPECT_THROW(SlamPublisher{o}, ConfigError);
  o = loopback("bad namespace!");
  EXPECT_THROW(SlamSubscriber{o}, ConfigError);
  o = loopback();
  o.loopback_only = false;
  o.interface_allowlist = {"eth0"};
  EXPECT_THROW(SlamPublisher{o}, ConfigError);
}

}  // namespace
}  // namespace qdslam::transport
