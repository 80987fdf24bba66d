// The OpenIGTLink endpoint of qdslam-server: a TCP server (18944 by default, loopback unless
// configured) that streams the laparoscope's pose (TRANSFORM), the dense cloud, the sparse map
// and the keyframe path (POLYDATA), the current frame (IMAGE) and the tracking state (STRING,
// STATUS) to every connected client: 3D Slicer's OpenIGTLinkIF, PLUS, MITK, CustusX.
//
// Never stalls the pipeline:
//  * publish_* only posts: the pose is packed at once (a few hundred bytes), clouds and images
//    are packed on the endpoint's own latest-wins stages, once for all clients.
//  * Every client has one Stage per channel (core/base/stage.hpp) writing to its socket: poses and
//    state drop the oldest beyond 64 waiting, clouds, the path and images are latest-wins. A client
//    that stops reading holds up only its own stages, and is disconnected once a write has waited
//    `send_timeout_ms`; a client that vanishes is dropped at its first failed write.
//  * What clients send is read on the endpoint's I/O thread and checked: a header that is not
//    OpenIGTLink (bad version, type name, device name, or a body larger than 16 MB) disconnects
//    that client with a log line. Queries are answered with the newest message of the device
//    asked for (or of every device of that type when the name is empty): GET_TRANS (a TRANSFORM),
//    GET_POLYDATA, GET_IMAGE, GET_STATUS, GET_STRING (3D Slicer's "query remote"); other messages
//    are read and ignored.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <string>
#include <thread>
#include <vector>

#include "core/base/stage.hpp"
#include "core/base/stage_stats.hpp"
#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "server/integrations/igtl_messages.hpp"
#include "server/server_config.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::server {

class IgtlServer {
 public:
  // Binds and listens (`config.port` 0 = any free port, see port()). Throws IoError naming the
  // address and port when that fails (in use, not an address of this host).
  explicit IgtlServer(const OpenIgtlinkConfig& config);
  ~IgtlServer();  // disconnects every client, joins
  IgtlServer(const IgtlServer&) = delete;
  IgtlServer& operator=(const IgtlServer&) = delete;

  int port() const { return port_; }
  std::size_t clients() const;
  std::uint64_t clients_dropped() const { return dropped_clients_; }  // disconnected for garbage or stalls
  // The endpoint's row of the status topic, "openigtlink": messages written to clients and the
  // write time of each (p50 / p99), clients disconnected for garbage or stalls (dropped), clients
  // connected (queue depth) of max_clients (capacity).
  transport::StageStatus status() const;

  // Thread-safe; none of them waits for a client.
  void publish_pose(double stamp, const SE3d& T_map_camera);
  void publish_dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud);
  void publish_sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud);
  void publish_path(double stamp, const Trajectory& keyframes);
  // A tracked frame: sent every image_every-th call when send_image is on (resized by image_scale).
  void publish_frame(double stamp, const cv::Mat& image);
  // The tracking state (STRING) and a status code (STATUS: 1 OK while the pose is live, 4 NOT_FOUND
  // when tracking is lost, 13 NOT_READY before the map exists).
  void publish_state(double stamp, const std::string& tracking_state, const std::string& text);
  bool wants_frames() const { return config_.send_image; }

  // Waits until every message posted so far was written to every connected client (or dropped);
  // false on timeout. For tests and the end of a run.
  bool flush(std::chrono::milliseconds timeout);

 private:
  enum Channel { kStream, kImage, kSparse, kDense, kPath, kChannels };
  struct Client;
  struct Stamped {
    double stamp = 0;
    std::shared_ptr<const PointCloud> cloud;
    Trajectory path;
    cv::Mat image;
  };

  // Posts `message` on `channel` of every client and keeps it as the newest in `newest` (a slot
  // below, guarded by clients_mutex_).
  void broadcast(Channel channel, igtl_wire::Bytes message, igtl_wire::Bytes& newest);
  void io_loop();
  void accept_client();
  void answer(Client& c, const std::string& type, const std::string& device);  // a GET_ query
  void drop(const std::shared_ptr<Client>& c, const std::string& why);

  const OpenIgtlinkConfig config_;
  int listen_fd_ = -1;
  int wake_fd_ = -1;  // eventfd: ends the I/O thread
  int port_ = 0;
  mutable std::mutex clients_mutex_;
  std::vector<std::shared_ptr<Client>> clients_;
  // The newest message per channel (clouds, path, image: also for clients that connect later) and
  // of the pose and the state (for queries). Guarded by clients_mutex_.
  std::array<igtl_wire::Bytes, kChannels> last_;
  igtl_wire::Bytes last_pose_, last_string_, last_status_;
  std::atomic<std::uint64_t> dropped_clients_{0};
  std::atomic<std::uint64_t> frames_{0};
  StageStats writes_{"openigtlink"};  // every message written to a client, and its write time
  std::uint64_t next_client_ = 0;
  // Packing off the caller's thread, once for every client (latest-wins).
  std::unique_ptr<Stage<Stamped>> dense_, sparse_, path_, image_;
  std::thread io_thread_;
};

}  // namespace qdslam::server
