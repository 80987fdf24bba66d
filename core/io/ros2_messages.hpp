// ROS 2 messages as MCAP recordings carry them: each message's CDR bytes (XCDR1 little-endian,
// the encoding ROS 2 puts on the wire: a 4-byte encapsulation header, then the fields, each
// primitive aligned to its size counted from after that header, strings as uint32 length with the
// NUL included, sequences as uint32 count) and each type's `ros2msg` schema (its definition, then
// every type it uses after a line of 80 '=' and "MSG: pkg/Type", as rosbag2 writes them).
//
// Types: geometry_msgs/msg/PoseStamped, tf2_msgs/msg/TFMessage, nav_msgs/msg/Path,
// sensor_msgs/msg/PointCloud2 (the byte layout of core/io/cloud_codec.hpp) and
// qdslam_msgs/msg/Status (transport/idl/qdslam_msgs/msg/Status.idl, the server's status topic).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"  // SE3d, Trajectory

namespace qdslam::ros2 {

using Bytes = std::vector<std::uint8_t>;

// The schema name and ros2msg definition of a type.
struct MessageType {
  std::string name;        // e.g. "geometry_msgs/msg/PoseStamped"
  std::string definition;  // ros2msg text with its dependencies
};
MessageType pose_stamped_type();
MessageType tf_message_type();
MessageType path_type();
MessageType point_cloud2_type();
MessageType status_type();

// Times are seconds (split into the message's sec / nanosec; negative or non-finite: 0).
Bytes pose_stamped(double stamp, const std::string& frame, const SE3d& T_frame_body);
// One transform, parent -> child (T_parent_child).
Bytes tf_message(double stamp, const std::string& parent, const std::string& child, const SE3d& T_parent_child);
// The poses, each stamped with its own time, in `frame`.
Bytes path(double stamp, const std::string& frame, const Trajectory& poses);
Bytes point_cloud2(double stamp, const std::string& frame, const PointCloud& cloud);

// qdslam_msgs/msg/Status, field for field (docs/transport.md).
struct StageStatusFields {
  std::string name;
  double latency_p50_ms = 0, latency_p99_ms = 0;
  std::uint32_t queue_depth = 0, queue_capacity = 0;
  std::uint64_t processed = 0, dropped = 0;
  double cpu_s = 0;
};
struct StatusFields {
  double stamp = 0;
  std::string frame;
  std::string tracking_state, tracking_reason;
  double fps = 0;
  std::vector<StageStatusFields> stages;
  std::uint32_t keyframes = 0;
  std::uint64_t sparse_points = 0, dense_points = 0;
  std::string source_state, source_message;
  bool exploration_finished = false;
  double dense_agreement = -1, dense_median_relative = -1, dense_coverage = -1;
  std::uint64_t map_id = 0;
  std::uint32_t maps = 0, maps_in_atlas = 0, maps_merged = 0, loops_closed = 0;
};
Bytes status(const StatusFields& s);

// Nanoseconds of a time in seconds (0 for negative or non-finite times), for MCAP log times.
std::uint64_t nanoseconds(double seconds);

}  // namespace qdslam::ros2
