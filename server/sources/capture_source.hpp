// The server-side capture interface: one object per camera or recorded sequence, chosen by
// `source.kind` (dataset | video | v4l2 | libcamera). Unlike core's FrameSource (offline, pull as
// fast as you like), a capture source waits for frames with a timeout, can be interrupted from
// another thread, and reports a lost device as DeviceLostError so that ReconnectingSource can
// reopen it.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "core/base/error.hpp"
#include "core/geometry/camera.hpp"
#include "server/sources/pixel_formats.hpp"

namespace qdslam::server {

// The device went away or stopped delivering frames while it was streaming (unplugged cable,
// driver reset, frame timeout). Distinct from IoError at open time, which means "cannot start".
class DeviceLostError : public IoError {
 public:
  using IoError::IoError;
};

// A frame as it leaves the capture thread: either still raw (device formats, decoded later in the
// pre-processing stage so that capture never falls behind the driver) or already decoded (data
// sets and video files, which the core readers decode).
struct CapturedFrame {
  std::uint64_t sequence = 0;                         // 0, 1, 2 ... per source, continuing across reconnects
  double timestamp = 0.0;                             // seconds: recorded time for data sets, wall clock for cameras
  std::chrono::steady_clock::time_point captured_at;  // when the capture thread got it (latency)
  std::optional<RawImage> raw;                        // device frames
  cv::Mat image;                                      // decoded frames (8-bit BGR or grey)
};
using CapturedFramePtr = std::shared_ptr<const CapturedFrame>;

// What the source negotiated (after VIDIOC_S_FMT / libcamera validate()): may differ from what the
// config asked for; the server checks it against the calibration before it starts.
struct SourceFormat {
  int width = 0, height = 0;
  std::string pixel_format;  // name as in pixel_formats.hpp, or "decoded"
  double fps = 0.0;          // 0 = unknown
};

class CaptureSource {
 public:
  enum class Status { kFrame, kTimeout, kEnd };
  struct Result {
    Status status = Status::kTimeout;
    CapturedFrame frame;  // valid for kFrame
  };

  virtual ~CaptureSource() = default;
  // Opens and starts streaming. Throws IoError (or ConfigError for a setting the device refuses)
  // naming the device and what failed. Calling open() on an open source reopens it.
  virtual void open() = 0;
  // Waits up to `timeout` for the next frame. kEnd when a finite source is exhausted, kTimeout when
  // nothing came (or interrupt() was called). Throws DeviceLostError when the device is gone.
  virtual Result next(std::chrono::milliseconds timeout) = 0;
  // Stops streaming and releases the device; safe to call twice.
  virtual void close() = 0;
  // Wakes a next() blocked in another thread (it returns kTimeout); later calls are not affected.
  virtual void interrupt() = 0;

  virtual std::string description() const = 0;
  // Valid after open().
  virtual SourceFormat format() const = 0;
  // Calibration shipped with a data set; cameras have none (the config names a file).
  virtual std::optional<CameraIntrinsics> calibration() const { return std::nullopt; }
  // Field-of-view mask shipped with a data set (see FrameSource::fov_mask).
  virtual cv::Mat fov_mask() const { return {}; }
};

}  // namespace qdslam::server
