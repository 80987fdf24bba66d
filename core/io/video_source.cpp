// Video files through cv::VideoCapture (whatever backend OpenCV was built with).
#include <cmath>
#include <string>

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.hpp"
#include "core/io/dataset_sources.hpp"

namespace qdslam::io_detail {

namespace {

class VideoSource final : public FrameSource {
 public:
  explicit VideoSource(std::string path) : path_(std::move(path)) {
    try {
      cap_.open(path_);
    } catch (const cv::Exception& e) {
      throw IoError(path_ + ": cannot open video: " + e.what());
    }
    if (!cap_.isOpened()) throw IoError(path_ + ": cannot open as a video (missing, unreadable or unsupported)");
    const double fps = cap_.get(cv::CAP_PROP_FPS);
    fps_ = std::isfinite(fps) && fps > 0 && fps < 10000 ? fps : 0.0;
    const double count = cap_.get(cv::CAP_PROP_FRAME_COUNT);
    size_ = std::isfinite(count) && count > 0 && count < 1e9 ? static_cast<std::size_t>(count) : 0;
  }

  std::optional<Frame> next() override {
    cv::Mat img;
    bool ok = false;
    try {
      ok = cap_.read(img);
    } catch (const cv::Exception& e) {
      throw IoError(path_ + ": cannot decode frame " + std::to_string(index_) + ": " + e.what());
    }
    if (!ok || img.empty()) return std::nullopt;
    if (img.depth() != CV_8U) {
      cv::Mat eight;
      img.convertTo(eight, CV_8U, img.depth() == CV_16U ? 1.0 / 256.0 : 1.0);
      img = eight;
    }
    if (img.channels() == 4) cv::cvtColor(img, img, cv::COLOR_BGRA2BGR);
    Frame f;
    f.index = index_;
    if (fps_ > 0) {
      f.timestamp = static_cast<double>(index_) / fps_;
    } else {
      f.timestamp = cap_.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
    }
    f.image = img;
    f.name = "frame " + std::to_string(index_);
    ++index_;
    return f;
  }

  bool skip() override {
    bool ok = false;
    try {
      ok = cap_.grab();
    } catch (const cv::Exception& e) {
      throw IoError(path_ + ": cannot read frame " + std::to_string(index_) + ": " + e.what());
    }
    if (ok) ++index_;
    return ok;
  }

  std::size_t size() const override { return size_; }
  std::string description() const override {
    return "video " + path_ + " (" + (size_ ? std::to_string(size_) + " frames" : std::string("length unknown")) +
           (fps_ > 0 ? ", " + std::to_string(fps_) + " Hz" : std::string()) + ")";
  }
  std::optional<CameraIntrinsics> calibration() const override { return std::nullopt; }
  double fps() const override { return fps_; }

 private:
  std::string path_;
  cv::VideoCapture cap_;
  double fps_ = 0.0;
  std::size_t size_ = 0;
  std::size_t index_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> open_video(const std::string& path) { return std::make_unique<VideoSource>(path); }

}  // namespace qdslam::io_detail
