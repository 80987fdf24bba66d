// What the browser view's WebSocket carries (docs/integrations.md "Browser view", the page's
// viewer.js reads it): JSON text messages for the state and small things, little-endian binary
// messages for clouds and frames. Pure functions, so that the format is tested without sockets.
//
// Text, server to browser, each an object with "type":
//   hello   {mode: "live"|"offline", title, commands: [{name, argument, doc}], max_cloud_points}
//   status  the status topic's fields (tracking_state, tracking_reason, fps, keyframes,
//           sparse_points, dense_points, source_state, exploration_finished, dense_*, stages: [...])
//   pose    {stamp, T: 16 numbers, T_map_camera row-major}
//   path    {stamp, poses: [[tx, ty, tz, qx, qy, qz, qw], ...]} the keyframes, oldest first
//   reply   {id, ok, message, payload} the answer to a command
// Text, browser to server: {type: "command", id, command, argument}.
// Binary, server to browser; a 24-byte header, then the payload:
//   u32 kind (1 dense cloud, 2 sparse map, 3 frame), u32 count, f64 stamp, u32 a, u32 b
//   cloud: a = points before thinning; payload f32 xyz[count][3], then u8 rgb[count][3]
//   frame: a, b = width, height of the JPEG; count tracked features, f32 uv[count][2] in its
//          pixels, then the JPEG to the end of the message
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::server::viewer_wire {

enum class Kind : std::uint32_t { kDense = 1, kSparse = 2, kFrame = 3 };
inline constexpr std::size_t kHeaderBytes = 24;

struct CommandInfo {
  std::string name;
  std::string argument;  // empty: takes none
  std::string doc;
};

std::string hello(const std::string& mode, const std::string& title, const std::vector<CommandInfo>& commands,
                  int max_cloud_points);
std::string status(const transport::Status& s);
std::string pose(double stamp, const SE3d& T_map_camera);
std::string path(double stamp, const Trajectory& keyframes);
std::string reply(const transport::CommandReply& r, std::uint64_t id);

// Every max_points-th point or so (a regular stride; 0 = all), colours grey where the cloud has none.
std::string cloud(Kind kind, double stamp, const PointCloud& cloud, std::size_t max_points);
// `jpeg`: the encoded frame of width x height; features in its pixels.
std::string frame(double stamp, int width, int height, const std::vector<cv::Point2f>& features,
                  const std::vector<unsigned char>& jpeg);

// A command from the browser, or the reason it is not one (not JSON, no "command", ...).
struct ParsedCommand {
  std::uint64_t id = 0;
  transport::Command command;
  std::string error;  // non-empty: not a command
};
ParsedCommand parse_command(const std::string& text);

// The header of a binary message (for tests and tools); nullopt when too short or unknown.
struct BinaryHeader {
  Kind kind{};
  std::uint32_t count = 0;
  double stamp = 0;
  std::uint32_t a = 0, b = 0;
};
std::optional<BinaryHeader> read_header(const std::string& message);

}  // namespace qdslam::server::viewer_wire
