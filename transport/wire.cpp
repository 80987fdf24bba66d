// Conversions between qdslam types and the generated ROS 2 wire types (see wire.hpp).
#include "transport/wire.hpp"

#include <cmath>
#include <limits>

#include "core/base/error.hpp"
#include "core/io/cloud_codec.hpp"

namespace qdslam::transport::wire {
namespace {

geometry_msgs::msg::dds_::Quaternion_ to_quaternion(const SE3d& T) {
  Eigen::Quaterniond q(T.linear());
  q.normalize();
  geometry_msgs::msg::dds_::Quaternion_ out;
  out.x(q.x());
  out.y(q.y());
  out.z(q.z());
  out.w(q.w());
  return out;
}

SE3d from_parts(double tx, double ty, double tz, const geometry_msgs::msg::dds_::Quaternion_& q) {
  Eigen::Quaterniond e(q.w(), q.x(), q.y(), q.z());
  const double norm = e.norm();
  if (!(norm > 1e-12) || !std::isfinite(norm)) throw InputError("pose message: quaternion has zero or non-finite norm");
  e.coeffs() /= norm;
  SE3d T = SE3d::Identity();
  T.linear() = e.toRotationMatrix();
  T.translation() = Eigen::Vector3d(tx, ty, tz);
  return T;
}

std_msgs::msg::dds_::Header_ header(double stamp, const std::string& frame_id) {
  std_msgs::msg::dds_::Header_ h;
  h.stamp(to_time(stamp));
  h.frame_id(frame_id);
  return h;
}

}  // namespace

TimeMsg to_time(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0.0 ||
      seconds >= static_cast<double>(std::numeric_limits<std::int32_t>::max()))
    throw InputError("timestamp " + std::to_string(seconds) + " s: allowed 0 <= t < 2^31 s");
  double whole = std::floor(seconds);
  auto nanos = static_cast<std::int64_t>(std::llround((seconds - whole) * 1e9));
  if (nanos >= 1'000'000'000) {
    whole += 1.0;
    nanos -= 1'000'000'000;
  }
  TimeMsg t;
  t.sec(static_cast<std::int32_t>(whole));
  t.nanosec(static_cast<std::uint32_t>(nanos));
  return t;
}

double from_time(const TimeMsg& t) { return static_cast<double>(t.sec()) + 1e-9 * static_cast<double>(t.nanosec()); }

PoseStampedMsg to_pose_stamped(const StampedPose& pose, const std::string& frame_id) {
  PoseStampedMsg msg;
  msg.header(header(pose.timestamp, frame_id));
  const Eigen::Vector3d t = pose.T_w_c.translation();
  msg.pose().position().x(t.x());
  msg.pose().position().y(t.y());
  msg.pose().position().z(t.z());
  msg.pose().orientation(to_quaternion(pose.T_w_c));
  return msg;
}

StampedPose from_pose_stamped(const PoseStampedMsg& msg) {
  const auto& p = msg.pose().position();
  return {from_time(msg.header().stamp()), from_parts(p.x(), p.y(), p.z(), msg.pose().orientation())};
}

TfMsg to_tf(const StampedPose& pose, const std::string& parent_frame, const std::string& child_frame) {
  TransformStampedMsg ts;
  ts.header(header(pose.timestamp, parent_frame));
  ts.child_frame_id(child_frame);
  const Eigen::Vector3d t = pose.T_w_c.translation();
  ts.transform().translation().x(t.x());
  ts.transform().translation().y(t.y());
  ts.transform().translation().z(t.z());
  ts.transform().rotation(to_quaternion(pose.T_w_c));
  TfMsg msg;
  msg.transforms().push_back(std::move(ts));
  return msg;
}

PathMsg to_path(double stamp, const Trajectory& keyframes, const std::string& frame_id) {
  PathMsg msg;
  msg.header(header(stamp, frame_id));
  msg.poses().reserve(keyframes.size());
  for (const auto& kf : keyframes) msg.poses().push_back(to_pose_stamped(kf, frame_id));
  return msg;
}

Trajectory from_path(const PathMsg& msg) {
  Trajectory out;
  out.reserve(msg.poses().size());
  for (const auto& p : msg.poses()) out.push_back(from_pose_stamped(p));
  return out;
}

void to_point_cloud2(double stamp, const PointCloud& cloud, const std::string& frame_id, PointCloud2Msg& msg) {
  CloudLayout layout;
  pack_cloud(cloud, layout, msg.data());
  msg.header(header(stamp, frame_id));
  msg.height(layout.height);
  msg.width(layout.width);
  msg.fields().clear();
  for (const auto& f : layout.fields) {
    sensor_msgs::msg::dds_::PointField_ pf;
    pf.name(f.name);
    pf.offset(f.offset);
    pf.datatype(static_cast<std::uint8_t>(f.datatype));
    pf.count(f.count);
    msg.fields().push_back(std::move(pf));
  }
  msg.is_bigendian(layout.is_bigendian);
  msg.point_step(layout.point_step);
  msg.row_step(layout.row_step);
  msg.is_dense(layout.is_dense);
}

PointCloud from_point_cloud2(const PointCloud2Msg& msg) {
  PointCloud cloud;
  from_point_cloud2(msg, cloud);
  return cloud;
}

void from_point_cloud2(const PointCloud2Msg& msg, PointCloud& out) {
  CloudLayout layout;
  layout.height = msg.height();
  layout.width = msg.width();
  layout.is_bigendian = msg.is_bigendian();
  layout.point_step = msg.point_step();
  layout.row_step = msg.row_step();
  layout.is_dense = msg.is_dense();
  for (const auto& f : msg.fields())
    layout.fields.push_back({f.name(), f.offset(), static_cast<PointFieldType>(f.datatype()), f.count()});
  unpack_cloud(layout, msg.data().data(), msg.data().size(), out);
}

StatusMsg to_status(const Status& s) {
  StatusMsg msg;
  msg.header(header(s.stamp, ""));
  msg.tracking_state(s.tracking_state);
  msg.tracking_reason(s.tracking_reason);
  msg.fps(s.fps);
  for (const auto& st : s.stages) {
    qdslam_msgs::msg::dds_::StageStatus_ m;
    m.name(st.name);
    m.latency_p50_ms(st.latency_p50_ms);
    m.latency_p99_ms(st.latency_p99_ms);
    m.queue_depth(st.queue_depth);
    m.queue_capacity(st.queue_capacity);
    m.processed(st.processed);
    m.dropped(st.dropped);
    m.cpu_s(st.cpu_s);
    msg.stages().push_back(std::move(m));
  }
  msg.keyframes(s.keyframes);
  msg.sparse_points(s.sparse_points);
  msg.dense_points(s.dense_points);
  msg.source_state(s.source_state);
  msg.source_message(s.source_message);
  msg.exploration_finished(s.exploration_finished);
  msg.dense_agreement(s.dense_agreement);
  msg.dense_median_relative(s.dense_median_relative);
  msg.dense_coverage(s.dense_coverage);
  msg.map_id(s.map_id);
  msg.maps(s.maps);
  msg.maps_in_atlas(s.maps_in_atlas);
  msg.maps_merged(s.maps_merged);
  msg.loops_closed(s.loops_closed);
  return msg;
}

Status from_status(const StatusMsg& msg) {
  Status s;
  s.stamp = from_time(msg.header().stamp());
  s.tracking_state = msg.tracking_state();
  s.tracking_reason = msg.tracking_reason();
  s.fps = msg.fps();
  for (const auto& m : msg.stages())
    s.stages.push_back({m.name(), m.latency_p50_ms(), m.latency_p99_ms(), m.queue_depth(), m.queue_capacity(),
                        m.processed(), m.dropped(), m.cpu_s()});
  s.keyframes = msg.keyframes();
  s.sparse_points = msg.sparse_points();
  s.dense_points = msg.dense_points();
  s.source_state = msg.source_state();
  s.source_message = msg.source_message();
  s.exploration_finished = msg.exploration_finished();
  s.dense_agreement = msg.dense_agreement();
  s.dense_median_relative = msg.dense_median_relative();
  s.dense_coverage = msg.dense_coverage();
  s.map_id = msg.map_id();
  s.maps = msg.maps();
  s.maps_in_atlas = msg.maps_in_atlas();
  s.maps_merged = msg.maps_merged();
  s.loops_closed = msg.loops_closed();
  return s;
}

CommandMsg to_command(const Command& c) {
  CommandMsg msg;
  msg.request_id(c.request_id);
  msg.client_id(c.client_id);
  msg.command(c.command);
  msg.argument(c.argument);
  return msg;
}

Command from_command(const CommandMsg& msg) {
  return {msg.request_id(), msg.client_id(), msg.command(), msg.argument()};
}

CommandReplyMsg to_reply(const CommandReply& r) {
  CommandReplyMsg msg;
  msg.request_id(r.request_id);
  msg.client_id(r.client_id);
  msg.ok(r.ok);
  msg.message(r.message);
  msg.payload(r.payload);
  return msg;
}

CommandReply from_reply(const CommandReplyMsg& msg) {
  return {msg.request_id(), msg.client_id(), msg.ok(), msg.message(), msg.payload()};
}

}  // namespace qdslam::transport::wire
