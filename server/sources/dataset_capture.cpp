// DatasetCapture (see dataset_capture.hpp).
#include "server/sources/dataset_capture.hpp"

#include "core/base/error.hpp"

namespace qdslam::server {

DatasetCapture::DatasetCapture(std::string path, DatasetFormat format, bool realtime, std::size_t max_frames,
                               double speed, double unknown_rate_fps, bool preload)
    : path_(std::move(path)),
      dataset_format_(format),
      realtime_(realtime),
      max_frames_(max_frames),
      speed_(speed),
      unknown_rate_fps_(unknown_rate_fps),
      preload_(preload) {
  if (!(speed_ > 0)) throw ConfigError("source.speed must be > 0 (got " + std::to_string(speed_) + ")");
  if (realtime_ && !(unknown_rate_fps_ > 0))
    throw ConfigError("source.fps must be > 0 to pace a recording (got " + std::to_string(unknown_rate_fps_) + ")");
}

void DatasetCapture::open() {
  source_ = open_dataset(path_, dataset_format_);
  delivered_ = 0;
  preloaded_.clear();
  preloaded_bytes_ = 0;
  preloaded_frames_ = 0;
  if (preload_) {
    // Every frame the replay will deliver (max_frames of them at most), before the first goes out.
    while (!max_frames_ || preloaded_.size() < max_frames_) {
      std::optional<Frame> f = source_->next();
      if (!f) break;
      preloaded_bytes_ += f->image.total() * f->image.elemSize();
      preloaded_.push_back(std::move(*f));
    }
    preloaded_frames_ = preloaded_.size();
  }
  pending_ = read();
  if (!pending_) throw IoError(path_ + ": the data set has no frames");
  first_timestamp_ = pending_->timestamp;
  format_ = {pending_->image.cols, pending_->image.rows, "decoded", source_->fps()};
}

std::optional<Frame> DatasetCapture::read() {
  if (!preload_) return source_->next();
  if (preloaded_.empty()) return std::nullopt;
  Frame f = std::move(preloaded_.front());
  preloaded_.pop_front();
  return f;
}

void DatasetCapture::close() {
  source_.reset();
  pending_.reset();
  preloaded_.clear();
}

void DatasetCapture::interrupt() {
  std::lock_guard lock(mutex_);
  interrupted_ = true;
  wake_.notify_all();
}

std::string DatasetCapture::description() const {
  if (!source_) return path_;
  if (preload_)
    return describe_pacing() + ", " + std::to_string(preloaded_frames_) + " frames preloaded (" +
           std::to_string(preloaded_bytes_ >> 20) + " MiB)";
  return describe_pacing();
}

std::string DatasetCapture::describe_pacing() const {
  if (!realtime_) return source_->description() + " (as fast as possible)";
  if (source_->fps() <= 0)
    return source_->description() + " (no recorded rate: paced at " +
           std::to_string(unknown_rate_fps_ * speed_).substr(0, 5) + " fps, source.fps x source.speed)";
  if (speed_ == 1.0) return source_->description() + " (paced at the recorded rate)";
  return source_->description() + " (paced at " + std::to_string(speed_).substr(0, 4) + "x the recorded rate)";
}

std::optional<CameraIntrinsics> DatasetCapture::calibration() const {
  return source_ ? source_->calibration() : std::nullopt;
}

cv::Mat DatasetCapture::fov_mask() const { return source_ ? source_->fov_mask() : cv::Mat(); }

CaptureSource::Result DatasetCapture::next(std::chrono::milliseconds timeout) {
  if (!source_) throw IoError(path_ + ": the data set is not open");
  if (!pending_ || (max_frames_ && delivered_ >= max_frames_)) return {Status::kEnd, {}};
  // The recording's clock starts with the first frame asked for, not at open(): the server opens
  // its source before it waits for subscribers.
  if (delivered_ == 0) start_ = std::chrono::steady_clock::now();
  if (realtime_) {
    // The frame's due time on the recording's own clock (its timestamps; i / fps when they do not
    // increase, e.g. a video without timestamps). A recording whose rate is unknown numbers its
    // frames instead (an image folder named by frame number, without times): paced by them as
    // seconds it would play at one frame a second, so it plays at source.fps.
    double offset = pending_->timestamp - first_timestamp_;
    if (source_->fps() <= 0) {
      offset = static_cast<double>(delivered_) / unknown_rate_fps_;
    } else if (!(offset >= 0.0)) {
      offset = static_cast<double>(delivered_) / source_->fps();
    }
    const auto due = start_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                  std::chrono::duration<double>(std::max(offset, 0.0) / speed_));
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    std::unique_lock lock(mutex_);
    wake_.wait_until(lock, std::min(due, deadline), [&] { return interrupted_; });
    if (interrupted_) {
      interrupted_ = false;
      return {Status::kTimeout, {}};
    }
    if (std::chrono::steady_clock::now() < due) return {Status::kTimeout, {}};
  }
  Result r;
  r.status = Status::kFrame;
  r.frame.sequence = delivered_++;
  r.frame.timestamp = pending_->timestamp;
  r.frame.captured_at = std::chrono::steady_clock::now();
  r.frame.image = std::move(pending_->image);
  pending_ = read();
  return r;
}

}  // namespace qdslam::server
