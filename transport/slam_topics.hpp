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
  // Frames of rt/<ns>/camera_pose, rt/tf (world -> camera) and the clouds.
  std::string world_frame = "map";
  std::string camera_frame = "camera";
  // Bandwidth cap for the cloud and keyframe writers in MB/s, 0 = none. Without a cap a cloud
  // goes out as one burst: ideal for shared memory (local Fast DDS readers), but UDP readers
  // (other hosts, other DDS vendors) drop most of a 16 MB burst and recover it by repeated
  // NACKs. Set it when such readers subscribe to clouds (docs/transport.md has measurements).
  double cloud_rate_limit_mbps = 0.0;
};

// The commands a SlamPublisher accepts; anything else gets an error reply without reaching the handler.
const std::vector<std::string>& known_commands();

// rt/<ns>/status, own type (qdslam_msgs::msg::dds_::Status_).
struct StageStatus {
  std::string name;
  double latency_p50_ms = 0, latency_p99_ms = 0;
  std::uint32_t queue_depth = 0, queue_capacity = 0;
  std::uint64_t processed = 0, dropped = 0;
  // CPU time the stage has used so far (s): its own threads', or its calls' thread CPU; 0 where it
  // is not measured. The row "process" holds the whole process's, for the stages' shares.
  double cpu_s = 0;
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
  // The held-out-view check of the final dense cloud (core/dense/held_out.hpp): the fraction of
  // compared pixels whose depth agrees within 1 % with a keyframe that did not create the point,
  // the median relative difference, and the fraction of the keyframes' usable view covered.
  // -1 until finish_exploration has measured them.
  double dense_agreement = -1, dense_median_relative = -1, dense_coverage = -1;
  // The atlas (docs/slam.md "Multiple maps"): the map the poses, the sparse map and the clouds are
  // in now (a new map after a loss has another frame and scale; tracking back in an earlier map
  // returns to that map's), the maps started so far, those kept besides the active one, the maps
  // merged into the active one, and the loops closed.
  std::uint64_t map_id = 0;
  std::uint32_t maps = 0, maps_in_atlas = 0, maps_merged = 0, loops_closed = 0;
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
// publish_* never block on a slow or stalled subscriber: they post to a mailbox drained by one
// thread per topic (latest-wins for clouds, keyframes and status; poses queue up to 64, then the
// oldest is dropped). QoS: every
// topic reliable (ROS 2 tools' readers are reliable, and a best-effort writer would not match
// them); poses/tf volatile keep-last 32; clouds and keyframes transient-local keep-last 1;
// status transient-local keep-last 1 (docs/transport.md).
class SlamPublisher {
 public:
  explicit SlamPublisher(const DdsOptions& options);  // throws qdslam::Error naming what failed
  ~SlamPublisher();
  SlamPublisher(const SlamPublisher&) = delete;
  SlamPublisher& operator=(const SlamPublisher&) = delete;

  // Every publish_* throws InputError for a negative or non-finite stamp (in the caller's thread).
  // rt/<ns>/camera_pose (PoseStamped, frame_id world_frame) and rt/tf (world_frame -> camera_frame).
  void publish_pose(const StampedPose& T_w_c);
  // rt/<ns>/keyframes (nav_msgs Path).
  void publish_keyframes(double stamp, const Trajectory& keyframes);
  // rt/<ns>/sparse_map and rt/<ns>/dense_cloud (PointCloud2: x y z float32, rgb; the dense
  // cloud also normal_x/y/z and confidence when present). Transient-local.
  void publish_sparse_map(double stamp, const PointCloud& cloud);
  void publish_dense_cloud(double stamp, const PointCloud& cloud);
  // The same without copying the cloud (the publisher keeps the pointer until it is written).
  void publish_sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud);
  void publish_dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud);
  void publish_status(const Status& status);

  // Called for every valid command, one at a time in arrival order, on the publisher's command
  // thread (so a long command never stalls DDS reception); the returned reply is published
  // (request_id and client_id copied by the publisher). Exceptions from the handler become an
  // error reply; empty or unknown commands (see known_commands()) get an error reply without
  // reaching the handler. A resent request (same client_id and request_id) is answered from
  // a cache of recent replies, never executed twice.
  void on_command(std::function<CommandReply(const Command&)> handler);

  // Number of matched subscribers per topic (for readiness checks in tests and the status).
  std::size_t pose_subscribers() const;
  std::size_t cloud_subscribers() const;
  // Waits until at least `count` readers matched both camera_pose and dense_cloud; false on timeout.
  bool wait_for_subscribers(std::size_t count, std::chrono::milliseconds timeout);
  // Waits until everything published so far was written and acknowledged by every matched
  // reader; false on timeout. (Used before a large sample to a freshly matched CycloneDDS reader,
  // and by the benchmark; never needed for normal publishing.)
  bool wait_for_acknowledgments(std::chrono::milliseconds timeout);
  // Samples replaced in a mailbox before being written (a slow topic thread), over all topics.
  std::uint64_t replaced_samples() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Subscribes to the server's topics and sends commands. Callbacks run on DDS threads, one at a
// time per topic; the values they get are valid during the call (copy what you keep). Until a
// topic's callback is set its samples wait in the reader, so a transient-local cloud that
// arrived during construction is delivered when on_dense_cloud() is called. A callback must not
// set its own topic's callback. Callbacks can run until the destructor returns: whatever they
// capture must outlive the subscriber (declare it before the subscriber).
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
  // The id sent with every command (the constructor's client_id, or host-pid-counter when empty).
  const std::string& client_id() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qdslam::transport
