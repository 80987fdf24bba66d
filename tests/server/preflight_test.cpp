// The start-up checks: files the config names, camera kinds without a calibration, a calibration
// for another frame size, unknown plugins, and a device that is not there. Each error names the
// key and the value (so the operator knows what to fix) and has the type main() maps to its exit
// code (ConfigError -> 1, IoError from the source -> 2).
#include "server/preflight.hpp"

#include <gtest/gtest.h>

#include <fstream>

#include "core/io/calibration.hpp"
#include "server_test_util.hpp"

namespace qdslam::server {
namespace {

ServerConfig dataset_config() {
  ServerConfig c;
  c.source.path = test::synth_sequence();
  c.slam.postprocess.outlier_filter = "none";
  c.slam.postprocess.denoiser = "none";
  return c;
}

std::string config_error(const ServerConfig& c) {
  try {
    check_config(c, PluginRegistry::instance());
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "no error";
}

void expect_mentions(const std::string& msg, std::initializer_list<std::string> parts) {
  for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' missing in: " << msg;
}

TEST(Preflight, AGoodConfigPasses) {
  EXPECT_EQ(config_error(dataset_config()), "no error");
  const OpenedSource s = open_source(dataset_config());
  EXPECT_EQ(s.intrinsics.width, 320);
  EXPECT_EQ(s.calibration_origin, "the data set");
}

TEST(Preflight, MissingFilesAndFoldersNameTheKey) {
  ServerConfig c = dataset_config();
  c.source.calibration = "/nonexistent/calib.yaml";
  expect_mentions(config_error(c), {"source.calibration", "/nonexistent/calib.yaml", "does not exist"});
  c = dataset_config();
  c.source.path = "/nonexistent/seq";
  expect_mentions(config_error(c), {"source.path", "/nonexistent/seq"});
  c = dataset_config();
  c.transport.profile_file = "/nonexistent/profiles.xml";
  c.transport.profile = "qdslam_or_network";
  expect_mentions(config_error(c), {"transport.profile_file", "/nonexistent/profiles.xml"});
  c = dataset_config();
  c.output.save_map_on_exit = true;
  c.output.directory = "/proc/qdslam-cannot-write";
  expect_mentions(config_error(c), {"output.directory", "/proc/qdslam-cannot-write"});
  c = dataset_config();
  c.source.kind = "video";
  expect_mentions(config_error(c), {"source.path", "folder"});
}

TEST(Preflight, CamerasNeedACalibrationFile) {
  ServerConfig c = dataset_config();
  c.source.kind = "v4l2";
  expect_mentions(config_error(c), {"source.calibration", "v4l2"});
  c.source.kind = "libcamera";
  expect_mentions(config_error(c), {"source.calibration", "libcamera"});
}

TEST(Preflight, UnknownPluginsAreConfigErrorsListingWhatExists) {
  ServerConfig c = dataset_config();
  c.slam.densify.matcher = "sgbm";
  expect_mentions(config_error(c), {"sgbm", "ncc"});
  c = dataset_config();
  c.slam.postprocess.denoiser = "gaussian";
  expect_mentions(config_error(c), {"gaussian"});
  c = dataset_config();
  c.slam.densify.matcher_params["no_such_param"] = "1";
  expect_mentions(config_error(c), {"no_such_param"});
  // With densification off the plugins are not needed.
  c = dataset_config();
  c.slam.densify.enabled = false;
  c.slam.densify.matcher = "sgbm";
  EXPECT_EQ(config_error(c), "no error");
}

TEST(Preflight, CalibrationForAnotherSizeIsAConfigError) {
  testing::TempDir dir;
  CameraIntrinsics k;
  k.width = 640;
  k.height = 480;
  k.fx = k.fy = 500;
  k.cx = 320;
  k.cy = 240;
  write_opencv_calibration(dir.str("calib.yaml"), k);
  ServerConfig c = dataset_config();
  c.source.calibration = dir.str("calib.yaml");
  try {
    open_source(c);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    expect_mentions(e.what(), {"640x480", "320x240", "source.calibration", dir.str("calib.yaml")});
  }
  std::ofstream(dir.str("bad.yaml")) << "not: a calibration\n";
  c.source.calibration = dir.str("bad.yaml");
  EXPECT_THROW(open_source(c), ConfigError);
}

TEST(Preflight, MissingDeviceIsASourceError) {
  testing::TempDir dir;
  CameraIntrinsics k;
  k.width = 1280;
  k.height = 720;
  k.fx = k.fy = 900;
  k.cx = 640;
  k.cy = 360;
  write_opencv_calibration(dir.str("calib.yaml"), k);
  ServerConfig c;
  c.source.kind = "v4l2";
  c.source.device = "/dev/video99";
  c.source.calibration = dir.str("calib.yaml");
  EXPECT_EQ(config_error(c), "no error") << "the device is checked when the source opens";
  try {
    open_source(c);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    ADD_FAILURE() << "a missing device is not a config error: " << e.what();
  } catch (const IoError& e) {
    expect_mentions(e.what(), {"/dev/video99", "does not exist"});
  }
}

}  // namespace
}  // namespace qdslam::server
