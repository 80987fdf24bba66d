// Capture sources without a camera: the errors a missing or wrong V4L2 device gives, libcamera
// with no camera, the data set source (order, end, pacing interruptible), and reconnection with
// exponential back-off over a device double whose node is a file that is deleted mid-run.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.hpp"
#include "server/server_config.hpp"
#include "server/sources/dataset_capture.hpp"
#include "server/sources/libcamera_source.hpp"
#include "server/sources/reconnecting_source.hpp"
#include "server/sources/source_factory.hpp"
#include "server/sources/v4l2_source.hpp"
#include "server_test_util.hpp"

namespace qdslam::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

template <class E, class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  }
  return "no error";
}

TEST(V4l2Source, MissingDeviceIsAClearErrorAtOpen) {
  V4l2Source s(V4l2Settings{"/dev/video99"});
  const std::string msg = error_of<IoError>([&] { s.open(); });
  EXPECT_NE(msg.find("/dev/video99"), std::string::npos) << msg;
  EXPECT_NE(msg.find("does not exist"), std::string::npos) << msg;
  // Through the factory (what the server does at start-up): the same error, nothing retried.
  SourceConfig c;
  c.kind = "v4l2";
  c.device = "/dev/video99";
  auto wrapped = make_capture_source(c);
  EXPECT_NE(error_of<IoError>([&] { wrapped->open(); }).find("/dev/video99"), std::string::npos);
}

TEST(V4l2Source, FilesThatAreNotCaptureDevicesAreRefused) {
  testing::TempDir dir;
  std::ofstream(dir.str("plain")) << "x";
  V4l2Source plain(V4l2Settings{dir.str("plain")});
  EXPECT_NE(error_of<IoError>([&] { plain.open(); }).find("not a character device"), std::string::npos);
  V4l2Source null(V4l2Settings{"/dev/null"});
  const std::string msg = error_of<IoError>([&] { null.open(); });
  EXPECT_NE(msg.find("/dev/null"), std::string::npos) << msg;
  EXPECT_NE(msg.find("not a V4L2 device"), std::string::npos) << msg;
  // A closed source is not streaming: next() reports it as lost, never crashes.
  EXPECT_THROW(null.next(10ms), DeviceLostError);
}

TEST(LibcameraSource, NoCameraIsAClearErrorAndLoggingIsQuiet) {
  quiet_libcamera_logging();
  ASSERT_NE(std::getenv("LIBCAMERA_LOG_LEVELS"), nullptr);
  const auto ids = libcamera_camera_ids();
  LibcameraSource by_index(LibcameraSettings{});
  const std::string msg = error_of<IoError>([&] { by_index.open(); });
  if (ids.empty()) {
    EXPECT_NE(msg.find("no camera"), std::string::npos) << msg;
    EXPECT_NE(msg.find("0 cameras"), std::string::npos) << msg;
  }
  LibcameraSettings named;
  named.camera_id = "/no/such/camera";
  LibcameraSource by_id(named);
  const std::string msg2 = error_of<IoError>([&] { by_id.open(); });
  EXPECT_NE(msg2, "no error");
  if (!ids.empty()) {
    EXPECT_NE(msg2.find("/no/such/camera"), std::string::npos) << msg2;
  }
  // Two sources at once share the one CameraManager libcamera allows per process.
  LibcameraSource again(LibcameraSettings{});
  EXPECT_THROW(again.open(), IoError);
}

TEST(DatasetCapture, DeliversEveryFrameInOrderThenEnds) {
  DatasetCapture src(test::synth_sequence(), DatasetFormat::kAuto, false);
  src.open();
  EXPECT_EQ(src.format().width, 320);
  EXPECT_EQ(src.format().height, 240);
  ASSERT_TRUE(src.calibration());
  EXPECT_EQ(src.calibration()->width, 320);
  int n = 0;
  double last = -1;
  for (;;) {
    auto r = src.next(1s);
    if (r.status == CaptureSource::Status::kEnd) break;
    ASSERT_EQ(r.status, CaptureSource::Status::kFrame);
    EXPECT_EQ(r.frame.sequence, static_cast<std::uint64_t>(n));
    EXPECT_GT(r.frame.timestamp, last);
    EXPECT_FALSE(r.frame.raw);
    EXPECT_EQ(r.frame.image.type(), CV_8UC3);
    last = r.frame.timestamp;
    ++n;
  }
  EXPECT_EQ(n, test::kSynthFrames);
  EXPECT_EQ(src.next(1s).status, CaptureSource::Status::kEnd);
}

TEST(DatasetCapture, MaxFramesAndInterruptiblePacing) {
  DatasetCapture src(test::synth_sequence(), DatasetFormat::kAuto, true, 3);
  src.open();
  ASSERT_EQ(src.next(5s).status, CaptureSource::Status::kFrame);  // frame 0 is due at once
  src.interrupt();
  // Frame 1 is due 1/30 s later; an interrupt ends the wait with a timeout instead of the frame.
  EXPECT_EQ(src.next(10s).status, CaptureSource::Status::kTimeout);
  ASSERT_EQ(src.next(10s).status, CaptureSource::Status::kFrame);
  ASSERT_EQ(src.next(10s).status, CaptureSource::Status::kFrame);
  EXPECT_EQ(src.next(10s).status, CaptureSource::Status::kEnd);
}

TEST(DatasetCapture, SpeedScalesThePacing) {
  // At half speed, frame k is due k / 15 s after frame 0: four frames take at least 0.2 s.
  DatasetCapture src(test::synth_sequence(), DatasetFormat::kAuto, true, 4, 0.5);
  src.open();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 4; ++i) ASSERT_EQ(src.next(10s).status, CaptureSource::Status::kFrame);
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 190ms);
  EXPECT_NE(src.description().find("0.50x"), std::string::npos) << src.description();
  EXPECT_THROW(DatasetCapture(test::synth_sequence(), DatasetFormat::kAuto, true, 0, 0.0), ConfigError);
}

// Preloaded, the source decodes every frame at open(): the replay then no longer reads the files
// (deleted here after open()), and delivers the same frames in the same order.
TEST(DatasetCapture, PreloadDecodesEveryFrameAtOpen) {
  testing::TempDir dir;
  const fs::path copy = dir.path() / "seq";
  fs::copy(test::synth_sequence(), copy, fs::copy_options::recursive);
  DatasetCapture plain(test::synth_sequence(), DatasetFormat::kAuto, false, 5);
  DatasetCapture pre(copy.string(), DatasetFormat::kAuto, false, 5, 1.0, 30.0, true);
  plain.open();
  pre.open();
  EXPECT_EQ(plain.preloaded_bytes(), 0u);
  EXPECT_EQ(pre.preloaded_bytes(), 5u * 320 * 240 * 3);  // max_frames of them, not all 90
  EXPECT_NE(pre.description().find("preloaded"), std::string::npos) << pre.description();
  fs::remove_all(copy / "frames");
  for (int i = 0; i < 5; ++i) {
    const auto a = plain.next(1s), b = pre.next(1s);
    ASSERT_EQ(a.status, CaptureSource::Status::kFrame);
    ASSERT_EQ(b.status, CaptureSource::Status::kFrame) << "frame " << i;
    EXPECT_EQ(b.frame.sequence, a.frame.sequence);
    EXPECT_EQ(b.frame.timestamp, a.frame.timestamp);
    EXPECT_EQ(cv::norm(a.frame.image, b.frame.image, cv::NORM_INF), 0.0) << "frame " << i;
  }
  EXPECT_EQ(pre.next(1s).status, CaptureSource::Status::kEnd);
}

// An image folder named by frame number with poses by frame number (the real sinus sequence's
// layout) has no recorded rate: its timestamps are frame numbers. Paced, it plays at source.fps,
// not at one frame per "second" of frame numbers.
TEST(DatasetCapture, ARecordingWithoutARatePlaysAtTheConfiguredFps) {
  testing::TempDir dir;
  const fs::path frames = dir.path() / "frames";
  fs::create_directories(frames);
  std::ofstream poses(dir.path() / "poses_tum_format.txt");
  for (int i = 0; i < 5; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%08d.png", 2600 + 3 * i);  // numbers with gaps, as frames go missing
    cv::imwrite((frames / name).string(), cv::Mat(48, 64, CV_8UC3, cv::Scalar(40 * i, 80, 120)));
    poses << 2600 + 3 * i << " 0 0 " << i << " 0 0 0 1\n";
  }
  poses.close();
  DatasetCapture src(dir.path().string(), DatasetFormat::kAuto, true, 0, 1.0, 50.0);
  src.open();
  EXPECT_NE(src.description().find("no recorded rate: paced at 50"), std::string::npos) << src.description();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 5; ++i) {
    const auto r = src.next(30s);
    ASSERT_EQ(r.status, CaptureSource::Status::kFrame);
    EXPECT_DOUBLE_EQ(r.frame.timestamp, 2600.0 + 3 * i);  // the frame numbers stay the stamps
  }
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(took, 75ms);  // frame 4 is due 4 / 50 s after frame 0
  EXPECT_LT(took, 6s);    // by frame numbers as seconds it would be 12 s
  EXPECT_THROW(DatasetCapture(dir.path().string(), DatasetFormat::kAuto, true, 0, 1.0, 0.0), ConfigError);
}

TEST(DatasetCapture, MissingDataSetIsAnIoErrorNamingIt) {
  DatasetCapture src("/nonexistent/sequence", DatasetFormat::kAuto, false);
  EXPECT_NE(error_of<IoError>([&] { src.open(); }).find("/nonexistent/sequence"), std::string::npos);
}

// A device double: its "device node" is a file. open() fails while the file is missing; while
// streaming, a deleted file means the device is gone (as an unplugged camera's node vanishes).
class FileNodeCamera final : public CaptureSource {
 public:
  explicit FileNodeCamera(std::string node) : node_(std::move(node)) {}
  int opens = 0;

  void open() override {
    if (!fs::exists(node_)) throw IoError("camera node '" + node_ + "' does not exist");
    ++opens;
    open_ = true;
  }
  Result next(std::chrono::milliseconds) override {
    if (!open_) throw DeviceLostError("not streaming");
    if (!fs::exists(node_)) throw DeviceLostError("camera node '" + node_ + "' disappeared");
    Result r;
    r.status = Status::kFrame;
    r.frame.timestamp = static_cast<double>(++frames_);
    r.frame.image = cv::Mat(8, 8, CV_8UC1, cv::Scalar(frames_ % 256));
    return r;
  }
  void close() override { open_ = false; }
  void interrupt() override {}
  std::string description() const override { return "file camera " + node_; }
  SourceFormat format() const override { return {8, 8, "gray8", 30}; }

 private:
  std::string node_;
  bool open_ = false;
  int frames_ = 0;
};

// Calls next() until `done` or `max_calls` (each call waits at most `wait`).
template <class Done>
bool pump(ReconnectingSource& s, Done done, std::chrono::milliseconds wait, int max_calls = 2000) {
  for (int i = 0; i < max_calls; ++i) {
    if (done(s.next(wait))) return true;
  }
  return false;
}

TEST(ReconnectingSource, DeviceGoneThenBackWithExponentialBackoff) {
  testing::TempDir dir;
  const std::string node = dir.str("video0");
  std::ofstream(node) << "x";
  auto camera = std::make_unique<FileNodeCamera>(node);
  FileNodeCamera* cam = camera.get();
  ReconnectingSource s(std::move(camera), ReconnectPolicy{10ms, 40ms, 0});
  s.open();
  auto r = s.next(10ms);
  ASSERT_EQ(r.status, CaptureSource::Status::kFrame);
  EXPECT_EQ(r.frame.sequence, 0u);
  EXPECT_EQ(s.health().state, "ok");

  fs::remove(node);  // unplugged
  EXPECT_EQ(s.next(10ms).status, CaptureSource::Status::kTimeout);
  SourceHealth h = s.health();
  EXPECT_EQ(h.state, "reconnecting");
  EXPECT_NE(h.message.find("disappeared"), std::string::npos) << h.message;
  // Reopen attempts fail while the node is missing; the delay doubles up to the cap.
  ASSERT_TRUE(pump(
      s, [&](const CaptureSource::Result&) { return s.scheduled_delays().size() >= 5; }, 5ms));
  const auto delays = s.scheduled_delays();
  EXPECT_EQ(delays[0], 10ms);
  EXPECT_EQ(delays[1], 20ms);
  EXPECT_EQ(delays[2], 40ms);
  EXPECT_EQ(delays[3], 40ms);
  h = s.health();
  EXPECT_EQ(h.state, "reconnecting");
  EXPECT_GE(h.failed_attempts, 4u);
  EXPECT_NE(h.message.find("does not exist"), std::string::npos) << h.message;

  std::ofstream(node) << "x";  // plugged back in
  CaptureSource::Result frame;
  ASSERT_TRUE(pump(
      s,
      [&](const CaptureSource::Result& x) {
        frame = x;
        return x.status == CaptureSource::Status::kFrame;
      },
      10ms));
  EXPECT_EQ(frame.frame.sequence, 1u);  // numbering continues across the reconnect
  h = s.health();
  EXPECT_EQ(h.state, "ok");
  EXPECT_EQ(h.reconnects, 1u);
  EXPECT_EQ(h.failed_attempts, 0u);
  EXPECT_NE(h.message.find("reconnected"), std::string::npos);
  EXPECT_EQ(cam->opens, 2);

  // A second loss starts again from the initial delay.
  fs::remove(node);
  EXPECT_EQ(s.next(10ms).status, CaptureSource::Status::kTimeout);
  EXPECT_EQ(s.scheduled_delays().back(), 10ms);
}

TEST(ReconnectingSource, GivesUpAfterMaxAttempts) {
  testing::TempDir dir;
  const std::string node = dir.str("video0");
  std::ofstream(node) << "x";
  ReconnectingSource s(std::make_unique<FileNodeCamera>(node), ReconnectPolicy{10ms, 10ms, 3});
  s.open();
  fs::remove(node);
  std::string failure;
  for (int i = 0; i < 2000 && failure.empty(); ++i) {
    try {
      s.next(5ms);
    } catch (const SourceFailedError& e) {
      failure = e.what();
    }
  }
  EXPECT_NE(failure.find("giving up after 3"), std::string::npos) << failure;
  EXPECT_EQ(s.health().state, "failed");
}

TEST(ReconnectingSource, FirstOpenIsNotRetried) {
  testing::TempDir dir;
  ReconnectingSource s(std::make_unique<FileNodeCamera>(dir.str("missing")), ReconnectPolicy{});
  EXPECT_NE(error_of<IoError>([&] { s.open(); }).find("does not exist"), std::string::npos);
}

TEST(ReconnectingSource, EndOfRecordingIsReportedAsFinished) {
  SourceConfig c;
  c.path = test::synth_sequence();
  c.pace = "fast";
  c.max_frames = 2;
  auto s = make_capture_source(c);
  s->open();
  EXPECT_EQ(s->next(1s).status, CaptureSource::Status::kFrame);
  EXPECT_EQ(s->next(1s).status, CaptureSource::Status::kFrame);
  EXPECT_EQ(s->next(1s).status, CaptureSource::Status::kEnd);
  EXPECT_EQ(s->health().state, "finished");
}

}  // namespace
}  // namespace qdslam::server
