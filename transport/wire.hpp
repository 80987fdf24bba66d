// Internal to transport (and its tests): conversions between qdslam's types and the generated
// ROS 2 wire types. The generated headers are included only here and in transport's .cpp files.
#pragma once

#include <cstdint>
#include <string>

#include "builtin_interfaces/msg/Time.h"
#include "geometry_msgs/msg/PoseStamped.h"
#include "geometry_msgs/msg/TransformStamped.h"
#include "nav_msgs/msg/Path.h"
#include "qdslam_msgs/msg/Command.h"
#include "qdslam_msgs/msg/CommandReply.h"
#include "qdslam_msgs/msg/Status.h"
#include "sensor_msgs/msg/PointCloud2.h"
#include "tf2_msgs/msg/TFMessage.h"
#include "transport/slam_topics.hpp"

namespace qdslam::transport::wire {

using TimeMsg = builtin_interfaces::msg::dds_::Time_;
using PoseStampedMsg = geometry_msgs::msg::dds_::PoseStamped_;
using TransformStampedMsg = geometry_msgs::msg::dds_::TransformStamped_;
using TfMsg = tf2_msgs::msg::dds_::TFMessage_;
using PathMsg = nav_msgs::msg::dds_::Path_;
using PointCloud2Msg = sensor_msgs::msg::dds_::PointCloud2_;
using StatusMsg = qdslam_msgs::msg::dds_::Status_;
using CommandMsg = qdslam_msgs::msg::dds_::Command_;
using CommandReplyMsg = qdslam_msgs::msg::dds_::CommandReply_;

// Seconds <-> builtin_interfaces/Time (sec, nanosec in [0, 1e9)); negative and non-finite
// stamps are an InputError (ROS time is not negative here).
TimeMsg to_time(double seconds);
double from_time(const TimeMsg& t);

PoseStampedMsg to_pose_stamped(const StampedPose& pose, const std::string& frame_id);
StampedPose from_pose_stamped(const PoseStampedMsg& msg);
// One map -> camera transform.
TfMsg to_tf(const StampedPose& pose, const std::string& parent_frame, const std::string& child_frame);

PathMsg to_path(double stamp, const Trajectory& keyframes, const std::string& frame_id);
Trajectory from_path(const PathMsg& msg);

// Packs straight into msg.data() (capacity reused from a previous message).
void to_point_cloud2(double stamp, const PointCloud& cloud, const std::string& frame_id, PointCloud2Msg& msg);
PointCloud from_point_cloud2(const PointCloud2Msg& msg);
void from_point_cloud2(const PointCloud2Msg& msg, PointCloud& out);  // reuses out's capacity

StatusMsg to_status(const Status& status);
Status from_status(const StatusMsg& msg);

CommandMsg to_command(const Command& c);
Command from_command(const CommandMsg& msg);
CommandReplyMsg to_reply(const CommandReply& r);
CommandReply from_reply(const CommandReplyMsg& msg);

}  // namespace qdslam::transport::wire
