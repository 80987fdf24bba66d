// A complete qdslam-synth sequence on disk: files parse back with the project's readers, agree
// with each other (poses, calibration, surface, depth), are byte-identical for the same seed,
// and bad settings are rejected with messages naming the option.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <unistd.h>
#include <sstream>

#include "core/base/error.hpp"
#include "core/geometry/camera.hpp"
#include "core/io/calibration.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "synth/synth_test_files.hpp"
#include "tools/synth/sequence.hpp"
#include "tools/synth/writer.hpp"

namespace qdslam::synth {
namespace {
namespace fs = std::filesystem;

SynthConfig small_config(const std::string& dir, std::uint64_t seed) {
  SynthConfig c = test::small_config(dir, 128, 96, 4);
  c.seed = seed;
  c.depth = true;
  return c;
}

fs::path temp_dir(const std::string& name) { return test::temp_dir("test_" + name); }

class SynthOutput : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(temp_dir("seq"));
    generate_sequence(small_config(dir_->string(), 1), nullptr);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static fs::path* dir_;
};
fs::path* SynthOutput::dir_ = nullptr;

TEST_F(SynthOutput, FilesParseBack) {
  const fs::path& d = *dir_;
  for (int i = 0; i < 4; ++i) {
    const cv::Mat img = cv::imread((d / "frames" / frame_file_name(i)).string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(img.empty()) << i;
    EXPECT_EQ(img.type(), CV_8UC3);
    EXPECT_EQ(img.cols, 128);
    EXPECT_EQ(img.rows, 96);
    const cv::Mat depth = cv::imread((d / "depth" / frame_file_name(i)).string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(depth.empty());
    EXPECT_EQ(depth.type(), CV_16U);
  }
  EXPECT_FALSE(fs::exists(d / "frames" / frame_file_name(4)));

  const Trajectory gt = read_tum((d / "groundtruth.tum").string());
  ASSERT_EQ(gt.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(gt[static_cast<std::size_t>(i)].timestamp, i / 30.0, 1e-6);

  const CameraIntrinsics k = read_calibration((d / "calibration.yaml").string());
  EXPECT_EQ(k.width, 128);
  EXPECT_EQ(k.height, 96);
  EXPECT_NEAR(2.0 * std::atan(64.0 / k.fx) * 180.0 / M_PI, 70.0, 1e-6);
  EXPECT_FALSE(k.has_distortion());
  const CameraIntrinsics ros = read_calibration((d / "camera_info.yaml").string());
  EXPECT_NEAR(ros.fx, k.fx, 1e-6);
  EXPECT_NEAR(ros.cy, k.cy, 1e-6);

  const TriangleMesh mesh = read_ply_mesh((d / "surface.ply").string());
  EXPECT_GT(mesh.vertices.size(), 30000u);
  EXPECT_EQ(mesh.colors.size(), mesh.vertices.size());
  const ScalarField* views = mesh.scalar("views");
  ASSERT_NE(views, nullptr);
  ASSERT_EQ(views->values.size(), mesh.vertices.size());
  std::size_t seen = 0;
  for (float v : views->values) {
    EXPECT_GE(v, 0.0f);
    EXPECT_LE(v, 4.0f);
    seen += v > 0 ? 1 : 0;
  }
  EXPECT_GT(seen, 1000u);
  EXPECT_LT(seen, mesh.vertices.size() * 9 / 10);  // not the hidden flanks and the far walls

  const std::string readme = test::slurp(d / "README.txt");
  EXPECT_NE(readme.find("0.01 mm"), std::string::npos);
  EXPECT_NE(readme.find("T_w_c"), std::string::npos);
  EXPECT_NE(readme.find("Seed: 1"), std::string::npos);
  EXPECT_NE(readme.find("millimetres"), std::string::npos);
}

// Everything read from disk: a vertex seen in frame i, projected with the TUM pose and the
// calibration file, lands on a pixel whose depth PNG value is the vertex's depth.
TEST_F(SynthOutput, PosesCalibrationSurfaceAndDepthAgree) {
  const fs::path& d = *dir_;
  const Trajectory gt = read_tum((d / "groundtruth.tum").string());
  const PinholeCamera cam(read_calibration((d / "calibration.yaml").string()));
  const TriangleMesh mesh = read_ply_mesh((d / "surface.ply").string());
  const ScalarField* views = mesh.scalar("views");
  ASSERT_NE(views, nullptr);
  for (int i : {0, 3}) {
    const cv::Mat depth = cv::imread((d / "depth" / frame_file_name(i)).string(), cv::IMREAD_UNCHANGED);
    const SE3d T_c_w = gt[static_cast<std::size_t>(i)].T_w_c.inverse();
    int checked = 0, agree = 0;
    for (std::size_t v = 0; v < mesh.vertices.size(); v += 7) {
      if (views->values[v] <= 0.0f) continue;
      const Eigen::Vector3d p = T_c_w * mesh.vertices[v];
      const auto px = cam.project(p);
      if (!px || !cam.in_image(*px, 1.0)) continue;
      const int u0 = static_cast<int>(std::floor(px->x())), v0 = static_cast<int>(std::floor(px->y()));
      double lo = 1e9, hi = -1e9;
      for (int dv = 0; dv <= 1; ++dv)
        for (int du = 0; du <= 1; ++du) {
          const double z = depth.at<std::uint16_t>(v0 + dv, u0 + du) * kDepthUnitMm;
          lo = std::min(lo, z);
          hi = std::max(hi, z);
        }
      ++checked;
      if (lo > 0.0 && p.z() >= lo - 0.05 && p.z() <= hi + 0.05) ++agree;
    }
    EXPECT_GT(checked, 300) << "frame " << i;
    // Vertices seen in other frames may be occluded in this one; most are not.
    EXPECT_GE(agree, checked * 85 / 100) << "frame " << i;
  }
}

TEST_F(SynthOutput, SameSeedIsByteIdenticalAndOtherSeedsDiffer) {
  const fs::path again = temp_dir("again"), other = temp_dir("other");
  generate_sequence(small_config(again.string(), 1), nullptr);
  SynthConfig c2 = small_config(other.string(), 2);
  generate_sequence(c2, nullptr);
  for (const std::string f : {"frames/000000.png", "frames/000003.png", "depth/000002.png", "groundtruth.tum",
                              "surface.ply", "calibration.yaml", "camera_info.yaml", "README.txt"}) {
    EXPECT_EQ(test::slurp(*dir_ / f), test::slurp(again / f)) << f;
  }
  EXPECT_NE(test::slurp(*dir_ / "frames/000000.png"), test::slurp(other / "frames/000000.png"));
  EXPECT_NE(test::slurp(*dir_ / "groundtruth.tum"), test::slurp(other / "groundtruth.tum"));
  EXPECT_NE(test::slurp(*dir_ / "surface.ply"), test::slurp(other / "surface.ply"));
  fs::remove_all(again);
  fs::remove_all(other);
}

void expect_config_error(SynthConfig c, const std::string& option) {
  try {
    c.validate();
    ADD_FAILURE() << "accepted a bad " << option;
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(option), std::string::npos) << e.what();
  }
}

TEST(SynthConfigCheck, RejectsOutOfRangeSettings) {
  const SynthConfig ok = small_config("/tmp/unused", 1);
  EXPECT_NO_THROW(ok.validate());
  SynthConfig c = ok;
  c.width = 3000;
  expect_config_error(c, "--width");
  c = ok;
  c.width = 32;
  expect_config_error(c, "--width");
  c = ok;
  c.height = 1081;
  expect_config_error(c, "--height");
  c = ok;
  c.height = 63;
  expect_config_error(c, "--height");
  c = ok;
  c.frames = 0;
  expect_config_error(c, "--frames");
  c = ok;
  c.fps = 0.0;
  expect_config_error(c, "--fps");
  c = ok;
  c.noise = -1.0;
  expect_config_error(c, "--noise");
  c = ok;
  c.output.clear();
  expect_config_error(c, "--output");
  c = ok;
  c.distortion = {-9.0, 9.0, 0.0, 0.0, 0.0};  // folds over inside the image
  c.output = temp_dir("bad").string();
  EXPECT_THROW(generate_sequence(c, nullptr), ConfigError);
  fs::remove_all(c.output);
}

TEST(SynthDepthPng, UnitsAndRange) {
  cv::Mat z(1, 4, CV_32F);
  z.at<float>(0, 0) = 0.0f;
  z.at<float>(0, 1) = 123.456f;
  z.at<float>(0, 2) = 700.0f;  // beyond 655.35 mm: no reading
  z.at<float>(0, 3) = 0.004f;
  const cv::Mat u = depth_to_u16(z);
  EXPECT_EQ(u.at<std::uint16_t>(0, 0), 0);
  EXPECT_EQ(u.at<std::uint16_t>(0, 1), 12346);
  EXPECT_EQ(u.at<std::uint16_t>(0, 2), 0);
  EXPECT_EQ(u.at<std::uint16_t>(0, 3), 0);
}

}  // namespace
}  // namespace qdslam::synth
