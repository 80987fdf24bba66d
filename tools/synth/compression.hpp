// Lossy compression of the frames, as a laparoscopy tower's recorder applies it: H.264
// through OpenCV's FFmpeg backend when this OpenCV can encode it, else JPEG. The frames are
// still stored as PNG (the data-set readers stay as they are): each PNG holds the decoded,
// compression-degraded image.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>
#include <functional>
#include <string>

namespace qdslam::synth {

// True when OpenCV's FFmpeg backend encodes H.264 here: a few frames are encoded to a
// temporary MP4 in `scratch_dir` and must decode back.
bool h264_encoding_available(const std::string& scratch_dir);

// Encodes as JPEG at `quality` (1-100) and decodes again. Throws IoError if OpenCV fails.
cv::Mat jpeg_roundtrip(const cv::Mat& bgr, int quality);

// An H.264 (x264, OpenCV's default rate control: constant quality) MP4 of the frames, written
// while they are rendered and decoded once the sequence is complete.
class H264RoundTrip {
 public:
  // Throws IoError when the encoder cannot be opened.
  H264RoundTrip(std::string video_path, cv::Size size, double fps);
  ~H264RoundTrip();
  H264RoundTrip(const H264RoundTrip&) = delete;
  H264RoundTrip& operator=(const H264RoundTrip&) = delete;

  void add(const cv::Mat& bgr);
  // Closes the stream, decodes it and passes every frame in order to `sink` (index, image of
  // the original size), then deletes the video. Throws IoError when a frame is missing.
  void finish(const std::function<void(int, const cv::Mat&)>& sink);

 private:
  std::string path_;
  cv::Size size_, coded_;
  int frames_ = 0;
  cv::VideoWriter writer_;
};

}  // namespace qdslam::synth
