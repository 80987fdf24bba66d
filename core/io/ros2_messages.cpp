#include "core/io/ros2_messages.hpp"

#include <Eigen/Geometry>
#include <bit>
#include <cmath>
#include <cstring>

#include "core/io/cloud_codec.hpp"

namespace qdslam::ros2 {
namespace {

// XCDR1 little-endian: encapsulation header PLAIN_CDR_LE, alignment counted after it.
class Cdr {
 public:
  Cdr() : b_{0x00, 0x01, 0x00, 0x00} {}
  Bytes take() { return std::move(b_); }

  void u8(std::uint8_t v) { b_.push_back(v); }
  void boolean(bool v) { b_.push_back(v ? 1 : 0); }
  void u32(std::uint32_t v) { raw(v); }
  void i32(std::int32_t v) { raw(v); }
  void u64(std::uint64_t v) { raw(v); }
  void f64(double v) { raw(v); }
  void str(const std::string& s) {
    u32(static_cast<std::uint32_t>(s.size() + 1));
    b_.insert(b_.end(), s.begin(), s.end());
    b_.push_back(0);
  }
  void bytes(const std::vector<std::uint8_t>& d) {
    u32(static_cast<std::uint32_t>(d.size()));
    b_.insert(b_.end(), d.begin(), d.end());
  }
  void time(double seconds) {
    const std::uint64_t ns = nanoseconds(seconds);
    i32(static_cast<std::int32_t>(ns / 1000000000ull));
    u32(static_cast<std::uint32_t>(ns % 1000000000ull));
  }
  void header(double stamp, const std::string& frame) {
    time(stamp);
    str(frame);
  }
  void pose(const SE3d& T) {
    const Eigen::Quaterniond q(T.linear());
    for (int i = 0; i < 3; ++i) f64(T.translation()[i]);
    f64(q.x());
    f64(q.y());
    f64(q.z());
    f64(q.w());
  }

 private:
  template <class T>
  void raw(T v) {
    while ((b_.size() - 4) % sizeof(T) != 0) b_.push_back(0);
    unsigned char bytes[sizeof(T)];
    std::memcpy(bytes, &v, sizeof(T));  // little-endian hosts only (static_assert below)
    b_.insert(b_.end(), bytes, bytes + sizeof(T));
  }
  Bytes b_;
};
static_assert(std::endian::native == std::endian::little, "the CDR writer assumes a little-endian host");

const std::string kSeparator = "\n" + std::string(80, '=') + "\n";

std::string dependency(const std::string& name, const std::string& definition) {
  return kSeparator + "MSG: " + name + "\n" + definition;
}

const std::string kTime = "int32 sec\nuint32 nanosec\n";
const std::string kHeader = "builtin_interfaces/Time stamp\nstring frame_id\n";
const std::string kPoint = "float64 x\nfloat64 y\nfloat64 z\n";
const std::string kQuaternion = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const std::string kPose = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const std::string kPoseStamped = "std_msgs/Header header\ngeometry_msgs/Pose pose\n";

std::string header_deps() {
  return dependency("std_msgs/Header", kHeader) + dependency("builtin_interfaces/Time", kTime);
}
std::string pose_deps() {
  return dependency("geometry_msgs/Pose", kPose) + dependency("geometry_msgs/Point", kPoint) +
         dependency("geometry_msgs/Quaternion", kQuaternion);
}

}  // namespace

std::uint64_t nanoseconds(double seconds) {
  if (!(seconds > 0.0) || !std::isfinite(seconds)) return 0;
  return static_cast<std::uint64_t>(std::llround(seconds * 1e9));
}

MessageType pose_stamped_type() {
  return {"geometry_msgs/msg/PoseStamped", kPoseStamped + header_deps() + pose_deps()};
}

MessageType tf_message_type() {
  return {"tf2_msgs/msg/TFMessage",
          "geometry_msgs/TransformStamped[] transforms\n" +
              dependency("geometry_msgs/TransformStamped",
                         "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n") +
              header_deps() +
              dependency("geometry_msgs/Transform",
                         "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n") +
              dependency("geometry_msgs/Vector3", kPoint) + dependency("geometry_msgs/Quaternion", kQuaternion)};
}

MessageType path_type() {
  return {"nav_msgs/msg/Path", "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n" + header_deps() +
                                   dependency("geometry_msgs/PoseStamped", kPoseStamped) + pose_deps()};
}

MessageType point_cloud2_type() {
  return {
      "sensor_msgs/msg/PointCloud2",
      "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\n"
      "uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n" +
          header_deps() +
          dependency("sensor_msgs/PointField",
                     "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\n"
                     "uint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n")};
}

MessageType status_type() {
  return {"qdslam_msgs/msg/Status",
          "std_msgs/Header header\nstring tracking_state\nstring tracking_reason\nfloat64 fps\n"
          "qdslam_msgs/StageStatus[] stages\nuint32 keyframes\nuint64 sparse_points\nuint64 dense_points\n"
          "string source_state\nstring source_message\nbool exploration_finished\nfloat64 dense_agreement\n"
          "float64 dense_median_relative\nfloat64 dense_coverage\nuint64 map_id\nuint32 maps\nuint32 maps_in_atlas\n"
          "uint32 maps_merged\nuint32 loops_closed\n" +
              header_deps() +
              dependency("qdslam_msgs/StageStatus",
                         "string name\nfloat64 latency_p50_ms\nfloat64 latency_p99_ms\nuint32 queue_depth\n"
                         "uint32 queue_capacity\nuint64 processed\nuint64 dropped\nfloat64 cpu_s\n")};
}

Bytes pose_stamped(double stamp, const std::string& frame, const SE3d& T) {
  Cdr c;
  c.header(stamp, frame);
  c.pose(T);
  return c.take();
}

Bytes tf_message(double stamp, const std::string& parent, const std::string& child, const SE3d& T) {
  Cdr c;
  c.u32(1);
  c.header(stamp, parent);
  c.str(child);
  c.pose(T);  // Transform: Vector3 translation + Quaternion rotation, the same fields as a Pose
  return c.take();
}

Bytes path(double stamp, const std::string& frame, const Trajectory& poses) {
  Cdr c;
  c.header(stamp, frame);
  c.u32(static_cast<std::uint32_t>(poses.size()));
  for (const StampedPose& p : poses) {
    c.header(p.timestamp, frame);
    c.pose(p.T_w_c);
  }
  return c.take();
}

Bytes point_cloud2(double stamp, const std::string& frame, const PointCloud& cloud) {
  CloudLayout layout;
  std::vector<std::uint8_t> data;
  pack_cloud(cloud, layout, data);
  Cdr c;
  c.header(stamp, frame);
  c.u32(layout.height);
  c.u32(layout.width);
  c.u32(static_cast<std::uint32_t>(layout.fields.size()));
  for (const PointFieldDesc& f : layout.fields) {
    c.str(f.name);
    c.u32(f.offset);
    c.u8(static_cast<std::uint8_t>(f.datatype));
    c.u32(f.count);
  }
  c.boolean(layout.is_bigendian);
  c.u32(layout.point_step);
  c.u32(layout.row_step);
  c.bytes(data);
  c.boolean(layout.is_dense);
  return c.take();
}

Bytes status(const StatusFields& s) {
  Cdr c;
  c.header(s.stamp, s.frame);
  c.str(s.tracking_state);
  c.str(s.tracking_reason);
  c.f64(s.fps);
  c.u32(static_cast<std::uint32_t>(s.stages.size()));
  for (const StageStatusFields& st : s.stages) {
    c.str(st.name);
    c.f64(st.latency_p50_ms);
    c.f64(st.latency_p99_ms);
    c.u32(st.queue_depth);
    c.u32(st.queue_capacity);
    c.u64(st.processed);
    c.u64(st.dropped);
    c.f64(st.cpu_s);
  }
  c.u32(s.keyframes);
  c.u64(s.sparse_points);
  c.u64(s.dense_points);
  c.str(s.source_state);
  c.str(s.source_message);
  c.boolean(s.exploration_finished);
  c.f64(s.dense_agreement);
  c.f64(s.dense_median_relative);
  c.f64(s.dense_coverage);
  c.u64(s.map_id);
  c.u32(s.maps);
  c.u32(s.maps_in_atlas);
  c.u32(s.maps_merged);
  c.u32(s.loops_closed);
  return c.take();
}

}  // namespace qdslam::ros2
