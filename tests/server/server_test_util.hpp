// Shared by the server tests: a small synthetic laparoscopy sequence (320x240, 90 frames, the synth
// library) generated once per build tree and a config that replays it, a BGR -> YUYV encoder (the
// camera side of a conversion, for raw frames), and a PublishSink that records what the pipeline
// publishes.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "integration/run_program.hpp"
#include "server/pipeline/publish_sink.hpp"
#include "server/server_config.hpp"
#include "server/sources/pixel_formats.hpp"
#include "tools/synth/sequence.hpp"

namespace qdslam::server::test {

inline constexpr int kSynthFrames = 90;

// The folder of the sequence (frames/, groundtruth.tum, calibration.yaml). Generated once into the
// build tree and reused by every test process (ctest runs each test alone): made in a scratch
// folder and renamed into place, so parallel tests never see half a sequence.
inline const std::string& synth_sequence() {
  static const std::string path = [] {
    namespace fs = std::filesystem;
    const fs::path target = fs::path(QDSLAM_BINARY_DIR) / "test-data" / "server_synth_320x240_90f_seed7";
    if (fs::exists(target / "groundtruth.tum")) return target.string();
    fs::create_directories(target.parent_path());
    const fs::path scratch = target.string() + ".tmp" + std::to_string(::getpid());
    synth::SynthConfig c;
    c.output = scratch.string();
    c.width = 320;
    c.height = 240;
    c.frames = kSynthFrames;
    c.seed = 7;  // a seed this small sweep initialises on (as in tests/integration)
    c.command_line = "qdslam server tests";
    synth::generate_sequence(c, nullptr);
    std::error_code ec;
    fs::rename(scratch, target, ec);
    if (ec) fs::remove_all(scratch, ec);  // another test process got there first: use its copy
    return target.string();
  }();
  return path;
}

// A server config replaying the synthetic sequence as fast as tracking goes, deterministically:
// each keyframe is mapped before the next frame (threaded mode cannot keep up at this size, see
// tests/integration/slam_test.cpp; the camera-like tests switch back), with the built-in
// post-processing (the tests are about the pipeline, not the plugins).
inline ServerConfig small_config() {
  ServerConfig c;
  c.source.kind = "dataset";
  c.source.path = synth_sequence();
  c.source.pace = "fast";
  c.pipeline.mapping = "sequential";
  c.slam.features.num_features = 1000;
  c.slam.postprocess.outlier_filter = "none";
  c.slam.postprocess.denoiser = "none";
  c.transport.status_period_ms = 100;
  return c;
}

// BT.601 limited-range YUYV, as a UVC camera sends it.
inline RawImage encode_yuyv(const cv::Mat& bgr) {
  RawImage raw;
  raw.format = PixelFormat::kYuyv;
  raw.width = bgr.cols;
  raw.height = bgr.rows;
  const std::size_t stride = 2 * static_cast<std::size_t>(bgr.cols);
  raw.bytes.resize(stride * static_cast<std::size_t>(bgr.rows));
  auto c8 = [](double x) { return static_cast<std::uint8_t>(std::lround(std::clamp(x, 0.0, 255.0))); };
  for (int y = 0; y < bgr.rows; ++y) {
    for (int x = 0; x + 1 < bgr.cols; x += 2) {
      double ys[2], us = 0, vs = 0;
      for (int k = 0; k < 2; ++k) {
        const cv::Vec3b p = bgr.at<cv::Vec3b>(y, x + k);
        const double b = p[0], g = p[1], r = p[2];
        ys[k] = 16 + 0.257 * r + 0.504 * g + 0.098 * b;
        us += 128 - 0.148 * r - 0.291 * g + 0.439 * b;
        vs += 128 + 0.439 * r - 0.368 * g - 0.071 * b;
      }
      std::uint8_t* q = raw.bytes.data() + stride * static_cast<std::size_t>(y) + 2 * static_cast<std::size_t>(x);
      q[0] = c8(ys[0]);
      q[1] = c8(us / 2);
      q[2] = c8(ys[1]);
      q[3] = c8(vs / 2);
    }
  }
  raw.planes.push_back({0, stride, raw.bytes.size()});
  return raw;
}

struct Recorded {
  std::vector<StampedPose> poses;
  std::vector<Trajectory> keyframe_paths;
  std::vector<std::shared_ptr<const PointCloud>> sparse_maps, dense_clouds;
  std::vector<transport::Status> statuses;
};

// Everything the pipeline published, with a bounded wait for a condition.
class RecordingSink final : public PublishSink, private Recorded {
 public:
  using Recorded::dense_clouds;
  using Recorded::keyframe_paths;
  using Recorded::poses;
  using Recorded::sparse_maps;
  using Recorded::statuses;
  // A consistent copy of what was published so far.
  Recorded copy() {
    std::lock_guard lock(mutex);
    return static_cast<const Recorded&>(*this);
  }

  void pose(const StampedPose& p) override {
    add([&] { poses.push_back(p); });
  }
  void keyframes(double, const Trajectory& k) override {
    add([&] { keyframe_paths.push_back(k); });
  }
  void sparse_map(double, std::shared_ptr<const PointCloud> c) override {
    add([&] { sparse_maps.push_back(c); });
  }
  void dense_cloud(double, std::shared_ptr<const PointCloud> c) override {
    add([&] { dense_clouds.push_back(c); });
  }
  void status(const transport::Status& s) override {
    add([&] { statuses.push_back(s); });
  }

  template <class Pred>
  bool wait_until(Pred pred, std::chrono::milliseconds timeout = std::chrono::seconds(30)) {
    std::unique_lock lock(mutex);
    return cv.wait_for(lock, timeout, [&] { return pred(*this); });
  }
  template <class F>
  auto locked(F f) {
    std::lock_guard lock(mutex);
    return f(*this);
  }

  std::mutex mutex;
  std::condition_variable cv;

 private:
  template <class F>
  void add(F f) {
    {
      std::lock_guard lock(mutex);
      f();
    }
    cv.notify_all();
  }
};

}  // namespace qdslam::server::test
