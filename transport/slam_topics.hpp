// qdslam::transport — the DDS side of qdslam, the only place DDS types live (DESIGN.md).
// The server publishes through SlamPublisher; clients (qdslam-echo, -record, -ctl, the
// qdslam::client library) subscribe through SlamSubscriber. Neither header exposes a Fast DDS
// type: the generated ROS 2 wire types stay inside transport's .cpp files.
//
// Wire layout is ROS 2's: type names `geometry_msgs::msg::dds_::PoseStamped_` etc., topic names
// `rt/<namespace>/camera_pose`, `rt/tf`, ... (see docs/transport.md).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam::transport {

// How the DomainParticipant is set up. Every test uses loopback_only = true.
struct DdsOptions {
  int domain_id = 0;
  std::string topic_namespace = "qdslam";  // topics rt/<ns>/camera_pose, ...
  // XML profile file (loaded with load_profiles()) and the participant profile in it; empty = built-in setup.
  std::string profile_file;
  std::string participant_profile;
  // Built-in setup (no profile file): SHM + UDPv4; an empty allow-list = all interfaces.
  std::vector<std::string> interface_allowlist;
  std::vector<std::string> initial_peers;  // unicast discovery peers, e.g. "127.0.0.1"
  // Forces the loopback-only transport (UDP allow-list 127.0.0.1, peers 127.0.0.1, SHM) whatever else is set.
  bool loopback_only = false;
};

// rt/<ns>/status, own type (qdslam_msgs::msg::dds_::Status_).
struct StageStatus {
  std::string name;
  double latency_p50_ms = 0, latency_p99_ms = 0;
  std::uint32_t queue_depth = 0, queue_capacity = 0;
  std::uint64_t processed = 0, dropped = 0;
};
struct Status {
  double stamp = 0;                   // seconds
  std::string tracking_state;         // NOT_INITIALIZED, INITIALIZING, OK, LOST, RELOCALIZED
  std::string tracking_reason;
  double fps = 0;
  std::vector<StageStatus> stages;
  std::uint32_t keyframes = 0;
  std::uint64_t sparse_points = 0, dense_points = 0;
  std::string source_state;           // "ok", "reconnecting", "finished", "failed"
  std::string source_message;
  bool exploration_finished = false;
};

// rt/<ns>/command and rt/<ns>/command_reply, own types. Commands: reset, finish_exploration,
// start_densification, stop_densification, save_map, save_cloud, set_matcher, set_denoiser, get_config.
struct Command {
  std::uint64_t request_id = 0;
  std::string client_id;   // who asked (replies carry it back)
  std::string command;
  std::string argument;    // path, plugin name, ... depending on the command
};
struct CommandReply {
  std::uint64_t request_id = 0;
  std::string client_id;
  bool ok = false;
  std::string message;  // human-readable result or error
  std::string payload;  // e.g. the YAML config for get_config
};

// Publishes the server's topics. Thread-safe: each publish_* may be called from any thread.
// publish_* never block on a slow or stalled subscriber (poses: best-effort keep-last 1 per
// reader history; clouds: reliable, transient-local, keep-last 1).
class SlamPublisher {
 public:
  explicit SlamPublisher(const DdsOptions& options);  // throws qdslam::Error naming what failed
  ~SlamPublisher();
  SlamPublisher(const SlamPublisher&) = delete;
  SlamPublisher& operator=(const SlamPublisher&) = delete;

  // rt/<ns>/camera_pose (PoseStamped, frame_id "map") and rt/tf (map -> camera).
  void publish_pose(const StampedPose& T_w_c);
  // rt/<ns>/keyframes (nav_msgs Path).
  void publish_keyframes(double stamp, const Trajectory& keyframes);
  // rt/<ns>/sparse_map and rt/<ns>/dense_cloud (PointCloud2: x y z float32, rgb; the dense
  // cloud also normal_x/y/z and confidence when present). Transient-local.
  void publish_sparse_map(double stamp, const PointCloud& cloud);
  void publish_dense_cloud(double stamp, const PointCloud& cloud);
  void publish_status(const Status& status);

  // Called on a DDS thread for every command; the returned reply is published (request_id and
  // client_id copied by the publisher). Exceptions from the handler become an error reply.
  void on_command(std::function<CommandReply(const Command&)> handler);

  // Number of matched subscribers per topic (for readiness checks in tests and the status).
  std::size_t pose_subscribers() const;
  std::size_t cloud_subscribers() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Subscribes to the server's topics and sends commands. Callbacks run on DDS threads.
class SlamSubscriber {
 public:
  explicit SlamSubscriber(const DdsOptions& options, std::string client_id = {});
  ~SlamSubscriber();
  SlamSubscriber(const SlamSubscriber&) = delete;
  SlamSubscriber& operator=(const SlamSubscriber&) = delete;

  void on_pose(std::function<void(const StampedPose&)> cb);
  void on_keyframes(std::function<void(double stamp, const Trajectory&)> cb);
  void on_sparse_map(std::function<void(double stamp, const PointCloud&)> cb);
  void on_dense_cloud(std::function<void(double stamp, const PointCloud&)> cb);
  void on_status(std::function<void(const Status&)> cb);

  // Sends a command and waits for its reply; nullopt on timeout (no server answered).
  std::optional<CommandReply> call(const std::string& command, const std::string& argument,
                                   std::chrono::milliseconds timeout);
  // Waits until a server's publishers are matched (discovery done); false on timeout.
  bool wait_for_server(std::chrono::milliseconds timeout);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qdslam::transport
