// Recorded sequences (synthetic, TUM-style folders, KITTI, video files) as a capture source, over
// core's open_dataset(). `pace: realtime` hands frames out at their recorded times, as a camera
// would (then frames can be dropped when tracking is slower than the recording); `fast` as soon as
// they are asked for, so that every frame is tracked. With `preload` every frame is decoded at
// open(), so that the replay's capture thread no longer decodes image files while it is paced: a
// camera (or capture card) delivers decoded frames, and decoding 1280x720 PNGs costs a third of a
// core at 30 fps, CPU the pipeline then lacks (qdslam-bench-server preloads by default).
#pragma once

#include <condition_variable>
#include <deque>
#include <mutex>

#include "core/io/frame_source.hpp"
#include "server/sources/capture_source.hpp"

namespace qdslam::server {

class DatasetCapture final : public CaptureSource {
 public:
  // `max_frames` 0 = all. `speed`: with `realtime`, the multiple of the recorded rate frames are
  // delivered at. `unknown_rate_fps`: the rate a recording without one is replayed at (its
  // timestamps are then frame numbers, not seconds). Nothing is read before open().
  DatasetCapture(std::string path, DatasetFormat format, bool realtime, std::size_t max_frames = 0, double speed = 1.0,
                 double unknown_rate_fps = kDefaultFrameRate, bool preload = false);

  void open() override;
  Result next(std::chrono::milliseconds timeout) override;
  void close() override;
  void interrupt() override;
  std::string description() const override;
  SourceFormat format() const override { return format_; }
  std::optional<CameraIntrinsics> calibration() const override;
  cv::Mat fov_mask() const override;
  // Bytes of image data decoded at open() (0 without preload).
  std::size_t preloaded_bytes() const { return preloaded_bytes_; }

 private:
  std::string path_;
  DatasetFormat dataset_format_;
  bool realtime_;
  std::size_t max_frames_;
  double speed_ = 1.0;
  double unknown_rate_fps_ = kDefaultFrameRate;
  bool preload_ = false;
  std::unique_ptr<FrameSource> source_;
  std::deque<Frame> preloaded_;  // with preload: the frames after pending_, decoded at open()
  std::size_t preloaded_bytes_ = 0, preloaded_frames_ = 0;
  std::optional<Frame> pending_;  // read ahead: the next frame, waiting for its time
  std::size_t delivered_ = 0;
  double first_timestamp_ = 0.0;
  std::chrono::steady_clock::time_point start_;
  SourceFormat format_;

  std::optional<Frame> read();  // the next frame: from preloaded_, or decoded now
  std::string describe_pacing() const;

  std::mutex mutex_;
  std::condition_variable wake_;
  bool interrupted_ = false;
};

}  // namespace qdslam::server
