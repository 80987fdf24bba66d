// JPEG and H.264 round trips of the synthetic frames.
#include "tools/synth/compression.hpp"

#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <system_error>
#include <vector>

#include "core/base/error.hpp"

namespace qdslam::synth {
namespace fs = std::filesystem;
namespace {

int avc1() { return cv::VideoWriter::fourcc('a', 'v', 'c', '1'); }

// 4:2:0 chroma needs even sizes: pad by repeating the last row / column.
cv::Mat pad_even(const cv::Mat& bgr, cv::Size coded) {
  if (bgr.size() == coded) return bgr;
  cv::Mat out;
  cv::copyMakeBorder(bgr, out, 0, coded.height - bgr.rows, 0, coded.width - bgr.cols, cv::BORDER_REPLICATE);
  return out;
}

}  // namespace

bool h264_encoding_available(const std::string& scratch_dir) {
  const fs::path file = fs::path(scratch_dir) / ".qdslam_h264_probe.mp4";
  bool ok = false;
  try {
    cv::VideoWriter w;
    if (w.open(file.string(), cv::CAP_FFMPEG, avc1(), 30.0, cv::Size(64, 48), true)) {
      cv::Mat m(48, 64, CV_8UC3, cv::Scalar(40, 90, 160));
      for (int i = 0; i < 3; ++i) w.write(m);
      w.release();
      cv::VideoCapture c(file.string(), cv::CAP_FFMPEG);
      int n = 0;
      cv::Mat r;
      while (c.read(r)) n += r.size() == m.size() ? 1 : 0;
      ok = n == 3;
    }
  } catch (const cv::Exception&) {
    ok = false;
  }
  std::error_code ec;
  fs::remove(file, ec);
  return ok;
}

cv::Mat jpeg_roundtrip(const cv::Mat& bgr, int quality) {
  std::vector<std::uint8_t> buf;
  cv::Mat out;
  try {
    if (!cv::imencode(".jpg", bgr, buf, {cv::IMWRITE_JPEG_QUALITY, quality})) throw IoError("JPEG encoding failed");
    out = cv::imdecode(buf, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    throw IoError(std::string("JPEG round trip failed: ") + e.what());
  }
  if (out.empty() || out.size() != bgr.size()) throw IoError("JPEG round trip failed: the image did not decode");
  return out;
}

H264RoundTrip::H264RoundTrip(std::string video_path, cv::Size size, double fps)
    : path_(std::move(video_path)), size_(size), coded_((size.width + 1) / 2 * 2, (size.height + 1) / 2 * 2) {
  bool ok = false;
  try {
    ok = writer_.open(path_, cv::CAP_FFMPEG, avc1(), fps, coded_, true);
  } catch (const cv::Exception& e) {
    throw IoError("cannot open an H.264 encoder for '" + path_ + "': " + e.what());
  }
  if (!ok) {
    throw IoError("cannot open an H.264 encoder for '" + path_ +
                  "' (OpenCV's FFmpeg backend cannot encode H.264 here; use --compression jpeg)");
  }
}

H264RoundTrip::~H264RoundTrip() {
  if (writer_.isOpened()) writer_.release();
  std::error_code ec;
  fs::remove(path_, ec);
}

void H264RoundTrip::add(const cv::Mat& bgr) {
  writer_.write(pad_even(bgr, coded_));
  ++frames_;
}

void H264RoundTrip::finish(const std::function<void(int, const cv::Mat&)>& sink) {
  writer_.release();
  cv::VideoCapture cap;
  try {
    cap.open(path_, cv::CAP_FFMPEG);
  } catch (const cv::Exception& e) {
    throw IoError("cannot decode '" + path_ + "': " + e.what());
  }
  if (!cap.isOpened()) throw IoError("cannot decode '" + path_ + "'");
  int n = 0;
  cv::Mat frame;
  while (n < frames_ && cap.read(frame)) {
    if (frame.size() != coded_) throw IoError("'" + path_ + "': decoded frame has the wrong size");
    sink(n, frame(cv::Rect(0, 0, size_.width, size_.height)));
    ++n;
  }
  if (n != frames_) {
    throw IoError("'" + path_ + "': decoded " + std::to_string(n) + " of " + std::to_string(frames_) + " frames");
  }
  cap.release();
  std::error_code ec;
  fs::remove(path_, ec);
}

}  // namespace qdslam::synth
