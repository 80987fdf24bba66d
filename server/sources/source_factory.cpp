// make_capture_source (see source_factory.hpp).
#include "server/sources/source_factory.hpp"

#include "server/sources/dataset_capture.hpp"
#include "server/sources/libcamera_source.hpp"
#include "server/sources/v4l2_source.hpp"

namespace qdslam::server {

std::unique_ptr<ReconnectingSource> make_capture_source(const SourceConfig& c) {
  std::unique_ptr<CaptureSource> device;
  if (c.kind == "dataset" || c.kind == "video") {
    const DatasetFormat format = c.kind == "video" ? DatasetFormat::kVideo : parse_dataset_format(c.format);
    device = std::make_unique<DatasetCapture>(c.path, format, c.pace == "realtime",
                                              static_cast<std::size_t>(c.max_frames), c.speed, c.fps, c.preload);
  } else if (c.kind == "v4l2") {
    device = std::make_unique<V4l2Source>(
        V4l2Settings{c.device, c.width, c.height, c.pixel_format, c.fps, c.buffers, c.frame_timeout_ms});
  } else if (c.kind == "libcamera") {
    device = std::make_unique<LibcameraSource>(LibcameraSettings{c.camera_id, c.camera_index, c.stream_role, c.width,
                                                                 c.height, c.pixel_format, c.fps, c.frame_timeout_ms});
  } else {
    throw ConfigError("config key 'source.kind': value '" + c.kind +
                      "' is out of the allowed range one of {dataset, video, v4l2, libcamera}");
  }
  const ReconnectPolicy policy{std::chrono::milliseconds(c.reconnect_initial_ms),
                               std::chrono::milliseconds(c.reconnect_max_ms), c.reconnect_max_attempts};
  return std::make_unique<ReconnectingSource>(std::move(device), policy);
}

}  // namespace qdslam::server
