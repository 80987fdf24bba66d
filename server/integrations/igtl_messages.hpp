// OpenIGTLink (version 1 headers, understood by every OpenIGTLink receiver: 3D Slicer's
// OpenIGTLinkIF, PLUS, MITK, CustusX) messages of what qdslam publishes, packed once into bytes
// that go to every client unchanged, and the check of what a client sends.
//
// Frame conventions (docs/integrations.md):
//   TRANSFORM  the camera's pose in the map, T_map_camera: its columns are the camera's axes in
//              the map frame (OpenCV camera: x right, y down, z along the view) and its position,
//              in map units. The map frame is the first keyframe's camera frame; it arrives in
//              Slicer's RAS world as it is (a parent transform registers it to a patient).
//   POLYDATA   points in the map frame, one vertex cell per point, and a 3-component point scalar
//              "RGB" (0..1) when the cloud has colours. The keyframe path is one line cell.
//   IMAGE      the current frame, RGB 8-bit, one slice, 1 unit per pixel spacing.
//   STRING / STATUS  the tracking state and the server's counters, as text and a status code.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam::server::igtl_wire {

using Bytes = std::shared_ptr<const std::vector<std::uint8_t>>;

inline constexpr std::size_t kHeaderBytes = 58;

// `stamp` is seconds (the frame's timestamp); device names longer than 20 bytes are cut.
Bytes pack_transform(const std::string& device, double stamp, const SE3d& T_map_camera);
// At most `max_points` points (0 = all): a cloud larger than that is thinned by a regular
// stride, so the budget keeps its spatial spread.
Bytes pack_points(const std::string& device, double stamp, const PointCloud& cloud, std::size_t max_points = 0);
// The keyframe positions as one polyline.
Bytes pack_path(const std::string& device, double stamp, const Trajectory& keyframes);
// BGR or grey 8-bit image, resized by `scale` (0 < scale <= 1) before packing.
Bytes pack_image(const std::string& device, double stamp, const cv::Mat& image, double scale = 1.0);
Bytes pack_string(const std::string& device, double stamp, const std::string& text);
// `code` is an OpenIGTLink status code (1 = OK, 13 = not ready, ...); `name` at most 20 bytes.
Bytes pack_status(const std::string& device, double stamp, int code, const std::string& name, const std::string& text);

// A message header a client sent, checked: the protocol version (1-3), the type name (upper-case
// letters, digits and '_', then NULs), the device name (printable or NUL) and the body size
// (at most `max_body`). Anything else is garbage: the error says what was wrong.
struct IncomingHeader {
  int version = 0;
  std::string type, device;
  std::uint64_t body_size = 0;
};
struct HeaderCheck {
  std::optional<IncomingHeader> header;
  std::string error;
};
HeaderCheck check_header(const std::uint8_t* bytes, std::uint64_t max_body);

}  // namespace qdslam::server::igtl_wire
