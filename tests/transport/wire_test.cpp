// ROS 2 wire names and conversions: registered type names, topic names, time, pose, PointCloud2.
#include <gtest/gtest.h>

#include <cmath>

#include "core/base/error.hpp"
#include "geometry_msgs/msg/PoseStampedPubSubTypes.h"
#include "nav_msgs/msg/PathPubSubTypes.h"
#include "qdslam_msgs/msg/CommandPubSubTypes.h"
#include "qdslam_msgs/msg/CommandReplyPubSubTypes.h"
#include "qdslam_msgs/msg/StatusPubSubTypes.h"
#include "sensor_msgs/msg/PointCloud2PubSubTypes.h"
#include "tf2_msgs/msg/TFMessagePubSubTypes.h"
#include "transport/dds_setup.hpp"
#include "transport/wire.hpp"

namespace qdslam::transport {
namespace {

TEST(Wire, TypeNamesAreRos2s) {
  EXPECT_STREQ(geometry_msgs::msg::dds_::PoseStamped_PubSubType().getName(), "geometry_msgs::msg::dds_::PoseStamped_");
  EXPECT_STREQ(tf2_msgs::msg::dds_::TFMessage_PubSubType().getName(), "tf2_msgs::msg::dds_::TFMessage_");
  EXPECT_STREQ(nav_msgs::msg::dds_::Path_PubSubType().getName(), "nav_msgs::msg::dds_::Path_");
  EXPECT_STREQ(sensor_msgs::msg::dds_::PointCloud2_PubSubType().getName(), "sensor_msgs::msg::dds_::PointCloud2_");
  EXPECT_STREQ(qdslam_msgs::msg::dds_::Status_PubSubType().getName(), "qdslam_msgs::msg::dds_::Status_");
  EXPECT_STREQ(qdslam_msgs::msg::dds_::Command_PubSubType().getName(), "qdslam_msgs::msg::dds_::Command_");
  EXPECT_STREQ(qdslam_msgs::msg::dds_::CommandReply_PubSubType().getName(), "qdslam_msgs::msg::dds_::CommandReply_");
}

TEST(Wire, TopicNamesCarryTheRosPrefix) {
  DdsOptions o;
  EXPECT_EQ(detail::topic_name(o, "camera_pose"), "rt/qdslam/camera_pose");
  o.topic_namespace = "/or2/qdslam/";
  EXPECT_EQ(detail::topic_name(o, "dense_cloud"), "rt/or2/qdslam/dense_cloud");
  o.topic_namespace = "";
  EXPECT_EQ(detail::topic_name(o, "status"), "rt/status");
  EXPECT_EQ(detail::global_topic_name("tf"), "rt/tf");
  o.topic_namespace = "a b";
  EXPECT_THROW(detail::topic_name(o, "status"), ConfigError);
}

TEST(Wire, TimeSplitsIntoSecAndNanosec) {
  auto t = wire::to_time(12.25);
  EXPECT_EQ(t.sec(), 12);
  EXPECT_EQ(t.nanosec(), 250000000u);
  t = wire::to_time(3.9999999999);  // rounds up to the next second, never nanosec == 1e9
  EXPECT_EQ(t.sec(), 4);
  EXPECT_EQ(t.nanosec(), 0u);
  EXPECT_NEAR(wire::from_time(wire::to_time(1702540000.123456)), 1702540000.123456, 1e-6);
  EXPECT_THROW(wire::to_time(-1.0), InputError);
  EXPECT_THROW(wire::to_time(std::nan("")), InputError);
}

TEST(Wire, PoseStampedRoundTrip) {
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(2.5, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.1, -20.0, 300.0);
  const auto msg = wire::to_pose_stamped({5.5, T}, "map");
  EXPECT_EQ(msg.header().frame_id(), "map");
  EXPECT_EQ(msg.header().stamp().sec(), 5);
  EXPECT_DOUBLE_EQ(msg.pose().position().z(), 300.0);
  const Eigen::Quaterniond q(T.linear());
  EXPECT_NEAR(std::abs(msg.pose().orientation().w()), std::abs(q.w()), 1e-12);
  const StampedPose back = wire::from_pose_stamped(msg);
  EXPECT_DOUBLE_EQ(back.timestamp, 5.5);
  EXPECT_TRUE(back.T_w_c.isApprox(T, 1e-12));

  const auto tf = wire::to_tf({5.5, T}, "map", "camera");
  ASSERT_EQ(tf.transforms().size(), 1u);
  EXPECT_EQ(tf.transforms()[0].header().frame_id(), "map");
  EXPECT_EQ(tf.transforms()[0].child_frame_id(), "camera");
  EXPECT_DOUBLE_EQ(tf.transforms()[0].transform().translation().y(), -20.0);

  auto zero = msg;
  zero.pose().orientation().w(0);
  zero.pose().orientation().x(0);
  zero.pose().orientation().y(0);
  zero.pose().orientation().z(0);
  EXPECT_THROW(wire::from_pose_stamped(zero), InputError);
}

TEST(Wire, PointCloud2MessageFields) {
  PointCloud c;
  c.points = {{1, 2, 3}, {4, 5, 6}, {7, 8, 9}};
  c.colors = {Rgb{1, 2, 3}, Rgb{4, 5, 6}, Rgb{7, 8, 9}};
  wire::PointCloud2Msg msg;
  wire::to_point_cloud2(2.0, c, "map", msg);
  EXPECT_EQ(msg.header().frame_id(), "map");
  EXPECT_EQ(msg.height(), 1u);
  EXPECT_EQ(msg.width(), 3u);
  EXPECT_EQ(msg.point_step(), 16u);
  EXPECT_EQ(msg.row_step(), 48u);
  EXPECT_FALSE(msg.is_bigendian());
  EXPECT_TRUE(msg.is_dense());
  ASSERT_EQ(msg.fields().size(), 4u);
  EXPECT_EQ(msg.fields()[3].name(), "rgb");
  EXPECT_EQ(msg.fields()[3].offset(), 12u);
  EXPECT_EQ(msg.fields()[3].datatype(), sensor_msgs::msg::dds_::PointField_Constants::FLOAT32_);
  EXPECT_EQ(msg.fields()[3].count(), 1u);
  EXPECT_EQ(msg.data().size(), 48u);
  const PointCloud back = wire::from_point_cloud2(msg);
  EXPECT_EQ(back.points, c.points);
  EXPECT_EQ(back.colors, c.colors);

  // Serialized size: the CDR encoding carries the 48 data bytes verbatim.
  sensor_msgs::msg::dds_::PointCloud2_PubSubType type;
  eprosima::fastrtps::rtps::SerializedPayload_t payload(type.getSerializedSizeProvider(&msg)());
  ASSERT_TRUE(type.serialize(&msg, &payload));
  wire::PointCloud2Msg decoded;
  ASSERT_TRUE(type.deserialize(&payload, &decoded));
  EXPECT_EQ(decoded, msg);
}

}  // namespace
}  // namespace qdslam::transport
