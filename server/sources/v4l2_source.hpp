// Video4Linux2 capture (UVC laparoscope cameras, HDMI/SDI grabbers): VIDIOC_QUERYCAP, format
// negotiation with VIDIOC_S_FMT, mmap streaming buffers (REQBUFS / QBUF / DQBUF), poll() with a
// timeout. Frames are copied out of the driver's buffer and the buffer is re-queued at once; the
// pixel conversion happens later (pixel_formats.hpp) on the pre-processing stage.
// Single-planar capture devices only: multi-planar ISP pipelines are libcamera's job.
#pragma once

#include <cstdint>
#include <vector>

#include "server/sources/capture_source.hpp"

namespace qdslam::server {

struct V4l2Settings {
  std::string device = "/dev/video0";
  int width = 1280, height = 720;
  std::string pixel_format = "auto";  // a pixel_formats.hpp name or auto
  double fps = 30.0;                  // 0 = leave the device's rate
  int buffers = 4;
  int frame_timeout_ms = 2000;  // no frame for this long while streaming = device lost
};

class V4l2Source final : public CaptureSource {
 public:
  explicit V4l2Source(V4l2Settings settings);
  ~V4l2Source() override;
  V4l2Source(const V4l2Source&) = delete;
  V4l2Source& operator=(const V4l2Source&) = delete;

  void open() override;
  Result next(std::chrono::milliseconds timeout) override;
  void close() override;
  void interrupt() override;
  std::string description() const override;
  SourceFormat format() const override { return format_; }

  // What the device offers (VIDIOC_ENUM_FMT), as fourcc strings; valid after open().
  const std::vector<std::string>& offered_formats() const { return offered_; }

 private:
  struct Buffer {
    void* data = nullptr;
    std::size_t length = 0;
  };
  void negotiate_format();
  void start_streaming();
  [[noreturn]] void lost(const std::string& why);

  V4l2Settings settings_;
  int fd_ = -1;
  int wake_fd_ = -1;  // eventfd: interrupt() wakes poll()
  std::string card_;
  std::vector<std::string> offered_;
  std::vector<Buffer> buffers_;
  bool streaming_ = false;
  PixelFormat pixel_format_ = PixelFormat::kYuyv;
  std::size_t stride_ = 0;
  SourceFormat format_;
  std::chrono::steady_clock::time_point last_frame_;
};

}  // namespace qdslam::server
