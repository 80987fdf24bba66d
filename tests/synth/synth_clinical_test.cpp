// The clinical-realism effects of qdslam-synth: the preset is deterministic per seed, the
// default output has none of its files, the given calibration is wrong within the stated
// bounds, instrument masks mark exactly the pixels the instruments change, glints add
// hundreds of tiny highlights, the ground truth stays the tissue at rest, and bad settings
// are rejected naming the option.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <unistd.h>

#include "core/base/error.hpp"
#include "core/io/calibration.hpp"
#include "core/io/ply.hpp"
#include "tools/synth/clinical.hpp"
#include "tools/synth/compression.hpp"
#include "synth/synth_test_files.hpp"
#include "tools/synth/sequence.hpp"
#include "tools/synth/writer.hpp"

namespace qdslam::synth {
namespace {
namespace fs = std::filesystem;

SynthConfig clinical_config(const fs::path& dir, std::uint64_t seed, int frames = 12) {
  SynthConfig c = test::small_config(dir, 160, 120, frames);
  c.seed = seed;
  c.depth = true;
  apply_clinical_preset(c);
  return c;
}

fs::path temp_dir(const std::string& name) { return test::temp_dir("clinical_" + name); }

std::set<std::string> names_in(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) out.insert(e.path().filename().string());
  return out;
}

std::set<std::string> files_under(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out.insert(fs::relative(e.path(), dir).string());
  return out;
}

cv::Mat read(const fs::path& p) { return cv::imread(p.string(), cv::IMREAD_UNCHANGED); }

class ClinicalSequence : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(temp_dir("seq"));
    generate_sequence(clinical_config(*dir_, 3), nullptr);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static fs::path* dir_;
};
fs::path* ClinicalSequence::dir_ = nullptr;

TEST_F(ClinicalSequence, WritesTheContractFiles) {
  const fs::path& d = *dir_;
  for (const char* f : {"calibration.yaml", "calibration_given.yaml", "camera_info_given.yaml", "groundtruth.tum",
                        "surface.ply", "README.txt"}) {
    EXPECT_TRUE(fs::is_regular_file(d / f)) << f;
  }
  const auto frames = names_in(d / "frames");
  EXPECT_EQ(frames.size(), 12u);
  EXPECT_EQ(names_in(d / "masks"), frames);
  EXPECT_FALSE(fs::exists(d / ".frames_h264.mp4"));  // the temporary video is gone
  const std::string readme = test::slurp(d / "README.txt");
  EXPECT_NE(readme.find("Clinical realism"), std::string::npos);
  EXPECT_NE(readme.find("masks/NNNNNN.png"), std::string::npos);
  EXPECT_NE(readme.find("JPEG at quality"), std::string::npos);
}

TEST_F(ClinicalSequence, SameSeedIsByteIdenticalOtherSeedDiffers) {
  const fs::path again = temp_dir("again"), other = temp_dir("other");
  generate_sequence(clinical_config(again, 3), nullptr);
  generate_sequence(clinical_config(other, 4), nullptr);
  const auto files = files_under(*dir_);
  ASSERT_EQ(files, files_under(again));
  for (const auto& f : files) EXPECT_TRUE(test::slurp(*dir_ / f) == test::slurp(again / f)) << f;
  EXPECT_NE(test::slurp(*dir_ / "frames/000005.png"), test::slurp(other / "frames/000005.png"));
  EXPECT_NE(test::slurp(*dir_ / "calibration_given.yaml"), test::slurp(other / "calibration_given.yaml"));
  fs::remove_all(again);
  fs::remove_all(other);
}

TEST_F(ClinicalSequence, GivenCalibrationIsWrongWithinBounds) {
  const CameraIntrinsics k = read_calibration((*dir_ / "calibration.yaml").string());
  const CameraIntrinsics g = read_calibration((*dir_ / "calibration_given.yaml").string());
  const CameraIntrinsics ros = read_calibration((*dir_ / "camera_info_given.yaml").string());
  EXPECT_NE(k.dist[0], 0.0);  // the frames have a k1 ...
  EXPECT_EQ(g.dist[0], 0.0);  // ... the given calibration does not model
  EXPECT_NEAR(ros.fx, g.fx, 1e-9);
  EXPECT_NEAR(ros.cx, g.cx, 1e-9);
  EXPECT_EQ(g.width, k.width);
  EXPECT_EQ(g.height, k.height);
  const double df = std::abs(g.fx / k.fx - 1.0);
  EXPECT_GE(df, 0.02 - 1e-12);
  EXPECT_LE(df, 0.04 + 1e-12);
  EXPECT_NEAR(g.fy / k.fy, g.fx / k.fx, 1e-12);
  EXPECT_LE(std::abs(g.cx - k.cx), 5.0);
  EXPECT_LE(std::abs(g.cy - k.cy), 5.0);
  EXPECT_TRUE(g.cx != k.cx || g.cy != k.cy);
}

TEST(ClinicalSchedule, BoundsOverManySeeds) {
  SceneOptions so;
  so.spacing_mm = 2.0;
  const Scene scene(so);
  const SweepTrajectory sweep(scene, 1, 10.0);
  const CameraIntrinsics truth = make_intrinsics(640, 480, 70.0);
  bool grew = false, shrank = false;
  for (std::uint64_t seed = 1; seed <= 40; ++seed) {
    SynthConfig c;
    c.seed = seed;
    apply_clinical_preset(c);
    const ClinicalSchedule s(c, scene, sweep);
    const CameraIntrinsics k = make_intrinsics(640, 480, 70.0, s.rendered_distortion());
    EXPECT_LE(k.dist[0], -0.06);
    EXPECT_GE(k.dist[0], -0.12);
    const CameraIntrinsics g = s.given_calibration(k);
    const double df = g.fx / truth.fx - 1.0;
    EXPECT_GE(std::abs(df), 0.02);
    EXPECT_LE(std::abs(df), 0.04);
    (df > 0 ? grew : shrank) = true;
    EXPECT_LE(std::abs(g.cx - truth.cx), 5.0);
    EXPECT_LE(std::abs(g.cy - truth.cy), 5.0);
    EXPECT_EQ(g.dist[0], 0.0);
    EXPECT_GE(s.jpeg_quality(), 70);
    EXPECT_LE(s.jpeg_quality(), 85);
    EXPECT_GE(s.breathing_hz(), 0.2);
    EXPECT_LE(s.breathing_hz(), 0.3);
    EXPECT_GE(s.breathing_amplitude(), 1.5);
    EXPECT_LE(s.breathing_amplitude(), 2.5);
    double smoke_max = 0.0, gain_min = 10.0, gain_max = 0.0, breath_max = 0.0;
    for (double t = 0.0; t <= 10.0; t += 0.05) {
      smoke_max = std::max(smoke_max, s.smoke(t));
      gain_min = std::min(gain_min, s.gain(t));
      gain_max = std::max(gain_max, s.gain(t));
      breath_max = std::max(breath_max, s.breathing_mm(t));
      EXPECT_GE(s.breathing_mm(t), 0.0);
    }
    EXPECT_GT(smoke_max, 0.4);
    EXPECT_LT(smoke_max, 0.9);
    EXPECT_DOUBLE_EQ(s.gain(0.0), 1.0);
    EXPECT_LT(gain_min, 0.9);  // it steps both ways
    EXPECT_GT(gain_max, 1.1);
    EXPECT_GE(gain_min, 0.5);
    EXPECT_LE(gain_max, 1.7);
    EXPECT_NEAR(breath_max, s.breathing_amplitude(), 0.05);
    EXPECT_EQ(s.instrument_plans().size(), 2u);
  }
  EXPECT_TRUE(grew && shrank);
  // Switched off, the schedule is neutral.
  SynthConfig off;
  const ClinicalSchedule n(off, scene, sweep);
  for (double t = 0.0; t <= 10.0; t += 0.5) {
    EXPECT_EQ(n.gain(t), 1.0);
    EXPECT_EQ(n.smoke(t), 0.0);
    EXPECT_EQ(n.breathing_mm(t), 0.0);
    EXPECT_TRUE(n.instruments(t).empty());
  }
  EXPECT_EQ(n.rendered_distortion(), off.distortion);
}

// Frames with and without instruments (no compression, so pixels compare exactly) differ
// exactly on the pixels the masks mark, and some frames have instrument pixels.
TEST(ClinicalInstruments, MasksMarkExactlyTheInstrumentPixels) {
  const fs::path with = temp_dir("with"), without = temp_dir("without");
  SynthConfig c = clinical_config(with, 5);
  c.compression = "none";
  c.depth = false;
  generate_sequence(c, nullptr);
  c.output = without.string();
  c.instruments = 0;
  c.clinical = false;
  generate_sequence(c, nullptr);
  EXPECT_FALSE(fs::exists(without / "masks"));
  int frames_with_instruments = 0;
  for (int i = 0; i < c.frames; ++i) {
    const std::string f = frame_file_name(i);
    const cv::Mat mask = read(with / "masks" / f);
    ASSERT_EQ(mask.type(), CV_8U);
    ASSERT_EQ(mask.size(), cv::Size(160, 120));
    const cv::Mat a = read(with / "frames" / f), b = read(without / "frames" / f);
    int marked = 0, changed_unmarked = 0, changed_marked = 0;
    for (int y = 0; y < mask.rows; ++y)
      for (int x = 0; x < mask.cols; ++x) {
        const std::uint8_t m = mask.at<std::uint8_t>(y, x);
        ASSERT_TRUE(m == 0 || m == 255);
        const bool changed = a.at<cv::Vec3b>(y, x) != b.at<cv::Vec3b>(y, x);
        marked += m ? 1 : 0;
        changed_marked += (m && changed) ? 1 : 0;
        changed_unmarked += (!m && changed) ? 1 : 0;
      }
    EXPECT_EQ(changed_unmarked, 0) << f;
    if (marked > 50) {
      ++frames_with_instruments;
      EXPECT_GT(changed_marked, marked / 2) << f;
    }
  }
  EXPECT_GE(frames_with_instruments, 3);
  fs::remove_all(with);
  fs::remove_all(without);
}

// Connected blobs of 1-12 near-white, unsaturated-colour pixels.
int small_highlights(const cv::Mat& bgr) {
  cv::Mat bright(bgr.size(), CV_8U, cv::Scalar(0));
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x) {
      const cv::Vec3b p = bgr.at<cv::Vec3b>(y, x);
      const int lo = std::min({p[0], p[1], p[2]}), hi = std::max({p[0], p[1], p[2]});
      if (lo >= 215 && hi - lo <= 40) bright.at<std::uint8_t>(y, x) = 255;
    }
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(bright, labels, stats, centroids, 8);
  int small = 0;
  for (int i = 1; i < n; ++i) small += stats.at<int>(i, cv::CC_STAT_AREA) <= 12 ? 1 : 0;
  return small;
}

TEST(ClinicalSparkles, HundredsOfTinyHighlights) {
  const fs::path on = temp_dir("sparkle"), off = temp_dir("plain");
  SynthConfig c = test::small_config(on, 640, 480, 1);
  c.noise = 0.0;
  SynthConfig preset;
  apply_clinical_preset(preset);
  c.sparkles = preset.sparkles;
  generate_sequence(c, nullptr);
  c.output = off.string();
  c.sparkles = 0.0;
  generate_sequence(c, nullptr);
  const int with = small_highlights(read(on / "frames/000000.png"));
  const int without = small_highlights(read(off / "frames/000000.png"));
  EXPECT_GE(with, 300) << "without sparkles: " << without;
  EXPECT_GE(with, without + 200);
  fs::remove_all(on);
  fs::remove_all(off);
}

// Breathing moves the rendered wall, never the ground truth: depth and surface are the rest
// geometry, and surface.ply says how far each vertex moves.
TEST(ClinicalBreathing, GroundTruthStaysAtRest) {
  const fs::path on = temp_dir("breath"), off = temp_dir("still");
  SynthConfig c = test::small_config(on, 128, 96, 3);
  c.depth = true;
  c.breathing = true;
  generate_sequence(c, nullptr);
  c.output = off.string();
  c.breathing = false;
  generate_sequence(c, nullptr);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(test::slurp(on / "depth" / frame_file_name(i)), test::slurp(off / "depth" / frame_file_name(i))) << i;
  }
  const TriangleMesh m = read_ply_mesh((on / "surface.ply").string());
  const ScalarField* b = m.scalar("breathing_mm");
  ASSERT_NE(b, nullptr);
  const auto [lo, hi] = std::minmax_element(b->values.begin(), b->values.end());
  EXPECT_EQ(*lo, 0.0f);  // the floor and organs are rigid
  EXPECT_GE(*hi, 1.5f);
  EXPECT_LE(*hi, 2.5f);
  EXPECT_EQ(read_ply_mesh((off / "surface.ply").string()).scalar("breathing_mm"), nullptr);
  fs::remove_all(on);
  fs::remove_all(off);
}

TEST(ClinicalCompression, JpegRoundTripDegradesButKeepsTheImage) {
  cv::Mat img(96, 128, CV_8UC3);
  cv::randu(img, 0, 255);
  cv::GaussianBlur(img, img, cv::Size(5, 5), 1.5);
  const cv::Mat j = jpeg_roundtrip(img, 75);
  ASSERT_EQ(j.size(), img.size());
  ASSERT_EQ(j.type(), CV_8UC3);
  const double err = cv::norm(img, j, cv::NORM_L1) / static_cast<double>(img.total() * 3);
  EXPECT_GT(err, 0.2);
  EXPECT_LT(err, 12.0);
}

// Where this OpenCV can encode H.264, the round trip gives every frame back, degraded a
// little (not byte-reproducible, so compared with tolerances).
TEST(ClinicalCompression, H264RoundTripWhenAvailable) {
  const fs::path scratch = temp_dir("h264");
  fs::create_directories(scratch);
  if (!h264_encoding_available(scratch.string())) GTEST_SKIP() << "OpenCV's FFmpeg backend cannot encode H.264 here";
  std::vector<cv::Mat> in;
  for (int i = 0; i < 6; ++i) {
    cv::Mat m(61, 83, CV_8UC3);  // odd sizes are padded for 4:2:0 and cropped back
    cv::randu(m, 0, 255);
    cv::GaussianBlur(m, m, cv::Size(9, 9), 3.0);
    cv::circle(m, {10 + 8 * i, 30}, 6, cv::Scalar(240, 240, 240), -1);
    in.push_back(m);
  }
  H264RoundTrip rt((scratch / "v.mp4").string(), in[0].size(), 30.0);
  for (const auto& m : in) rt.add(m);
  int n = 0;
  rt.finish([&](int i, const cv::Mat& out) {
    ASSERT_EQ(i, n);
    ASSERT_EQ(out.size(), in[0].size());
    const double err = cv::norm(in[static_cast<std::size_t>(i)], out, cv::NORM_L1) / static_cast<double>(out.total() * 3);
    EXPECT_GT(err, 0.05) << i;
    EXPECT_LT(err, 12.0) << i;
    ++n;
  });
  EXPECT_EQ(n, 6);
  EXPECT_FALSE(fs::exists(scratch / "v.mp4"));
  fs::remove_all(scratch);
}

TEST(ClinicalDefaults, PlainRunWritesNoneOfTheClinicalFiles) {
  const fs::path d = temp_dir("plain_files");
  SynthConfig c = test::small_config(d, 96, 72, 2);
  EXPECT_FALSE(c.any_clinical_effect());
  EXPECT_FALSE(c.writes_masks());
  generate_sequence(c, nullptr);
  EXPECT_EQ(names_in(d), (std::set<std::string>{"README.txt", "calibration.yaml", "camera_info.yaml", "frames",
                                                "groundtruth.tum", "surface.ply"}));
  EXPECT_EQ(test::slurp(d / "README.txt").find("Clinical"), std::string::npos);
  fs::remove_all(d);
}

void expect_config_error(SynthConfig c, const std::string& option, const std::string& range) {
  try {
    c.validate();
    ADD_FAILURE() << "accepted a bad " << option;
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(option), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(range), std::string::npos) << e.what();
  }
}

TEST(ClinicalConfigCheck, RejectsBadValues) {
  SynthConfig ok;
  ok.output = "/tmp/unused";
  apply_clinical_preset(ok);
  EXPECT_NO_THROW(ok.validate());
  SynthConfig c = ok;
  c.compression = "zip";
  expect_config_error(c, "--compression", "none, jpeg, h264, auto");
  c = ok;
  c.jpeg_quality = 101;
  expect_config_error(c, "--jpeg-quality", "[1, 100]");
  c = ok;
  c.jpeg_quality = -3;
  expect_config_error(c, "--jpeg-quality", "[1, 100]");
  c = ok;
  c.sparkles = -1.0;
  expect_config_error(c, "--sparkles", "[0, 400]");
  c = ok;
  c.sparkles = 1000.0;
  expect_config_error(c, "--sparkles", "[0, 400]");
  c = ok;
  c.instruments = 4;
  expect_config_error(c, "--instruments", "[0, 3]");
  c = ok;
  c.instruments = -1;
  expect_config_error(c, "--instruments", "[0, 3]");
}

}  // namespace
}  // namespace qdslam::synth

