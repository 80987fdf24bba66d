// The browser view: a small HTTP + WebSocket server (Boost.Beast, from Debian's libboost-dev) that
// serves the page (web/index.html, viewer.js, viewer.css), three.js from Debian's libjs-three
// (OR networks have no internet: nothing comes from a CDN), and streams to every connected browser
// what the server publishes: the pose, the keyframe path, the sparse map and the dense cloud
// (binary, thinned to a budget), the current frame with its tracked features, and the status.
// The browser's command buttons come back on the same WebSocket and go to the command handler.
// qdslam-server runs one beside DDS (integrations.viewer); qdslam-view runs one on an offline run.
//
// Why Beast: it is already on every machine that has PCL (libboost-dev), it does HTTP and
// WebSocket in one header-only library with asynchronous I/O and timeouts, and its compile cost
// stays in one translation unit (viewer_server.cpp). cpp-httplib in Debian 12 (0.11) has no
// WebSocket; websocketpp serves HTTP only as a side door.
//
// Never stalls the pipeline:
//  * publish_* only post. The pose and the status are encoded at once (a few hundred bytes);
//    clouds, the path and frames on the viewer's own latest-wins stages, once for every browser.
//  * One I/O thread runs every connection. Each browser has one latest-wins slot per kind of
//    message and at most one write in flight, so a slow browser gets the newest of each, never a
//    backlog; one whose write takes longer than send_timeout_ms is disconnected.
//  * Commands run on a stage of their own (finish_exploration may take seconds), and their replies
//    go back to the browser that asked.
//  * What browsers send is checked: a message that is not a command gets an error reply; a binary
//    message, one over 64 KB or a broken WebSocket frame closes that connection with a log line.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "server/integrations/viewer/viewer_config.hpp"
#include "server/integrations/viewer/viewer_protocol.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::server {

class ViewerServer {
 public:
  using CommandHandler = std::function<transport::CommandReply(const transport::Command&)>;

  // Binds and listens (`config.port` 0 = any free port, see port()). Throws IoError naming the
  // address and port when that fails, or the folders searched when the page is not found.
  // `mode` is "live" (the server) or "offline" (qdslam-view); `title` is shown in the page.
  ViewerServer(const ViewerConfig& config, std::string mode, std::string title);
  ~ViewerServer();  // closes every connection, joins
  ViewerServer(const ViewerServer&) = delete;
  ViewerServer& operator=(const ViewerServer&) = delete;

  int port() const;
  std::string url() const;  // http://bind:port/ (127.0.0.1 when bound to every interface)
  std::size_t clients() const;
  std::uint64_t clients_dropped() const;
  // The viewer's row of the status topic, "viewer": messages written to browsers and the write
  // time of each, browsers disconnected for stalls or bad input (dropped), browsers connected
  // (queue depth) of max_clients.
  transport::StageStatus status() const;

  // The commands offered as buttons, and who runs them (no handler: no buttons). Before any browser
  // connects.
  void set_commands(const std::vector<viewer_wire::CommandInfo>& commands, CommandHandler handler);

  // Thread-safe; none of them waits for a browser.
  void publish_pose(double stamp, const SE3d& T_map_camera);
  void publish_path(double stamp, const Trajectory& keyframes);
  void publish_sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud);
  void publish_dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud);
  void publish_status(const transport::Status& status);
  // A tracked frame and its tracked features (pixels of `image`); encoded at most image_rate_hz
  // times a second and only while a browser is connected.
  void publish_frame(double stamp, const cv::Mat& image, const std::vector<cv::Point2f>& features);
  bool wants_frames() const { return config_.send_image; }

  // Waits until every message posted so far was written to every connected browser (or replaced
  // by a newer one, or its browser dropped); false on timeout. For tests and the end of a run.
  bool flush(std::chrono::milliseconds timeout);

 private:
  struct Impl;
  const ViewerConfig config_;
  std::unique_ptr<Impl> impl_;
};

// The folder the page is served from: `configured` when set, else the installed folder
// (share/qdslam/viewer beside the program's bin/), else the source tree's. Throws IoError naming
// what was searched when none holds index.html.
std::string find_web_root(const std::string& configured);

}  // namespace qdslam::server
