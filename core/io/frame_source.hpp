// Offline frame sources over the data layouts we support: the synthetic generator's output,
// TUM-style image folders (+ rgb.txt / groundtruth), the KITTI odometry layout and video files.
// The server's device sources (libcamera, V4L2) implement the same interface in server/.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam {

struct Frame {
  std::size_t index = 0;          // 0-based position in the source
  double timestamp = 0.0;         // seconds
  cv::Mat image;                  // 8-bit BGR (or 8-bit grey for grey data sets)
  std::optional<SE3d> T_w_c_gt;   // ground truth, when the data set has it
  std::string name;               // file name or "frame <n>" for video
};

// The rate assumed for a recording that has none: an image folder without times is stamped at
// it, and the paced replays (qdslam-run --realtime, qdslam-bench) play a recording whose fps()
// is 0 at it.
inline constexpr double kDefaultFrameRate = 30.0;

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Next frame, or nullopt at the end. A frame file that cannot be read throws IoError naming it.
  virtual std::optional<Frame> next() = 0;
  // Moves past the next frame without decoding it where the source can (image files are not even
  // read; a video's frame is grabbed, not converted); false at the end.
  virtual bool skip() { return next().has_value(); }
  // Number of frames if known (0 = unknown, e.g. some video containers).
  virtual std::size_t size() const = 0;
  virtual std::string description() const = 0;
  // Calibration shipped with the data set, if any.
  virtual std::optional<CameraIntrinsics> calibration() const = 0;
  // Nominal frame rate (Hz) for pacing, 0 when unknown.
  virtual double fps() const = 0;
  // Valid-pixel mask shipped with the data set (8-bit, 255 = inside the endoscope's field of
  // view, 0 = outside; same size as the frames), or an empty Mat when there is none.
  virtual cv::Mat fov_mask() const { return {}; }
};

// Skips up to `count` frames (skip()); returns how many there were.
std::size_t skip_frames(FrameSource& source, std::size_t count);

enum class DatasetFormat { kAuto, kSynth, kTum, kKitti, kVideo };

// Parses "auto|synth|tum|kitti|video"; throws ConfigError naming the value and the allowed ones.
DatasetFormat parse_dataset_format(const std::string& name);

// Opens a data set. kAuto detects: a regular file -> video; DIR/frames + DIR/groundtruth.tum -> synth;
// DIR/image_l|image_0|image_2 + poses.txt|calib.txt -> kitti; otherwise a folder of images -> tum.
// Throws IoError naming the path when nothing recognisable is there.
std::unique_ptr<FrameSource> open_dataset(const std::string& path, DatasetFormat format = DatasetFormat::kAuto);

}  // namespace qdslam
