// libcamera capture (0.0.3 API): the process-wide CameraManager, a camera chosen by id or index,
// one stream (VideoRecording or Viewfinder role) at the configured size and pixel format, buffers
// from FrameBufferAllocator, and requests that are re-queued from requestCompleted as soon as their
// buffer has been copied out. libcamera types stay inside the .cpp (pimpl).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "server/sources/capture_source.hpp"

namespace qdslam::server {

struct LibcameraSettings {
  std::string camera_id;  // empty = camera_index
  int camera_index = 0;
  std::string stream_role = "video_recording";  // or viewfinder
  int width = 1280, height = 720;
  std::string pixel_format = "auto";
  double fps = 30.0;  // 0 = the pipeline's default
  int frame_timeout_ms = 2000;
};

// Ids of the cameras libcamera sees now (starts the shared CameraManager).
std::vector<std::string> libcamera_camera_ids();

// libcamera logs to stderr at INFO by default; unless the user set LIBCAMERA_LOG_LEVELS this makes
// it log errors only. Must run before the first CameraManager is created.
void quiet_libcamera_logging();

class LibcameraSource final : public CaptureSource {
 public:
  explicit LibcameraSource(LibcameraSettings settings);
  ~LibcameraSource() override;
  LibcameraSource(const LibcameraSource&) = delete;
  LibcameraSource& operator=(const LibcameraSource&) = delete;

  void open() override;
  Result next(std::chrono::milliseconds timeout) override;
  void close() override;
  void interrupt() override;
  std::string description() const override;
  SourceFormat format() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qdslam::server
