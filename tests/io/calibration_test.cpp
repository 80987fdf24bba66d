// Calibration files: writer/reader round trips, hand-written files of each format, error
// messages, and the calibrations shipped with the real data sets.
#include "core/io/calibration.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <string>

#include "core/base/error.hpp"
#include "temp_dir.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class Calibration : public ::testing::Test {
 protected:
  std::string write(const std::string& name, const std::string& text) const { return tmp_.write(name, text); }
  std::string path(const std::string& name) const { return tmp_.file(name); }

  // The message of the IoError that `read_calibration(file)` throws.
  static std::string error_of(const std::string& file) {
    try {
      read_calibration(file);
    } catch (const IoError& e) {
      return e.what();
    }
    ADD_FAILURE() << "read_calibration(" << file << ") did not throw IoError";
    return {};
  }

  test::TempDir tmp_;
};

CameraIntrinsics awkward_intrinsics() {
  CameraIntrinsics k;
  k.width = 1920;
  k.height = 1080;
  k.fx = 1000.0 / 3.0;
  k.fy = 0.1 + 0.2 + 700.0;
  k.cx = 959.5 + 1e-13;
  k.cy = 539.123456789012345;
  k.dist = {-0.35, 0.15, 1.0 / 7.0 * 1e-3, -2.2250738585072014e-308, 0.030000000000000002};
  return k;
}

void expect_same(const CameraIntrinsics& a, const CameraIntrinsics& b) {
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_EQ(a.fx, b.fx);
  EXPECT_EQ(a.fy, b.fy);
  EXPECT_EQ(a.cx, b.cx);
  EXPECT_EQ(a.cy, b.cy);
  for (size_t i = 0; i < 5; ++i) EXPECT_EQ(a.dist[i], b.dist[i]) << "coefficient " << i;
}

TEST_F(Calibration, OpenCvWriteThenReadIsExact) {
  const CameraIntrinsics k = awkward_intrinsics();
  const std::string p = path("calib.yml");
  write_opencv_calibration(p, k);
  expect_same(read_calibration(p), k);
}

TEST_F(Calibration, OpenCvWriterOutputLoadsInOpenCv) {
  const CameraIntrinsics k = awkward_intrinsics();
  const std::string p = path("calib.yml");
  write_opencv_calibration(p, k);
  cv::FileStorage fs(p, cv::FileStorage::READ);
  ASSERT_TRUE(fs.isOpened());
  EXPECT_EQ(static_cast<int>(fs["image_width"]), 1920);
  EXPECT_EQ(static_cast<int>(fs["image_height"]), 1080);
  cv::Mat m, d;
  fs["camera_matrix"] >> m;
  fs["distortion_coefficients"] >> d;
  ASSERT_EQ(m.rows, 3);
  ASSERT_EQ(m.cols, 3);
  EXPECT_EQ(m.at<double>(0, 0), k.fx);
  EXPECT_EQ(m.at<double>(0, 2), k.cx);
  EXPECT_EQ(m.at<double>(1, 1), k.fy);
  EXPECT_EQ(m.at<double>(1, 2), k.cy);
  EXPECT_EQ(m.at<double>(2, 2), 1.0);
  ASSERT_EQ(d.total(), 5u);
  for (int i = 0; i < 5; ++i) EXPECT_EQ(d.at<double>(i), k.dist[static_cast<size_t>(i)]);
}

TEST_F(Calibration, RosWriteThenReadIsExactAndComplete) {
  const CameraIntrinsics k = awkward_intrinsics();
  const std::string p = path("camera_info.yaml");
  write_ros_camera_info(p, k, "left_scope");
  expect_same(read_calibration(p), k);

  const YAML::Node root = YAML::LoadFile(p);
  EXPECT_EQ(root["camera_name"].as<std::string>(), "left_scope");
  EXPECT_EQ(root["distortion_model"].as<std::string>(), "plumb_bob");
  const auto r = root["rectification_matrix"]["data"].as<std::vector<double>>();
  EXPECT_EQ(r, (std::vector<double>{1, 0, 0, 0, 1, 0, 0, 0, 1}));
  EXPECT_EQ(root["projection_matrix"]["rows"].as<int>(), 3);
  EXPECT_EQ(root["projection_matrix"]["cols"].as<int>(), 4);
  const auto pm = root["projection_matrix"]["data"].as<std::vector<double>>();
  EXPECT_EQ(pm, (std::vector<double>{k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0}));
}

TEST_F(Calibration, HandWrittenRosCameraInfo) {
  const std::string p = write("left.yaml", R"(image_width: 640
image_height: 480
camera_name: narrow_stereo/left
camera_matrix:
  rows: 3
  cols: 3
  data: [430.15433, 0, 311.71228, 0, 430.60826, 221.06396, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.363528858080088, 0.16117037733986861, -8.1109585007538829e-05, -0.00044776712298447841, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [430.15433, 0, 311.71228, 0, 0, 430.60826, 221.06396, 0, 0, 0, 1, 0]
)");
  const CameraIntrinsics k = read_calibration(p);
  EXPECT_EQ(k.width, 640);
  EXPECT_EQ(k.height, 480);
  EXPECT_EQ(k.fx, 430.15433);
  EXPECT_EQ(k.fy, 430.60826);
  EXPECT_EQ(k.cx, 311.71228);
  EXPECT_EQ(k.cy, 221.06396);
  EXPECT_EQ(k.dist[0], -0.363528858080088);
  EXPECT_EQ(k.dist[1], 0.16117037733986861);
  EXPECT_EQ(k.dist[2], -8.1109585007538829e-05);
  EXPECT_EQ(k.dist[3], -0.00044776712298447841);
  EXPECT_EQ(k.dist[4], 0.0);
}

const char* const kOpenCvSampleYaml = R"(%YAML:1.0
---
calibration_time: "Mon 12 Feb 2024 10:00:00 CET"
nr_of_frames: 25
image_width: 1280
image_height: 720
board_width: 9
board_height: 6
square_size: 2.5e-02
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1234567890123457e+02, 0., 6.4012500000000000e+02, 0.,
       9.1100000000000000e+02, 3.6075000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -3.5000000000000000e-01, 1.5000000000000000e-01,
       1.2000000000000000e-03, -7.0000000000000000e-04,
       -2.0000000000000000e-02 ]
avg_reprojection_error: 2.1e-01
)";

TEST_F(Calibration, HandWrittenOpenCvYaml) {
  const CameraIntrinsics k = read_calibration(write("out_camera_data.yml", kOpenCvSampleYaml));
  EXPECT_EQ(k.width, 1280);
  EXPECT_EQ(k.height, 720);
  EXPECT_EQ(k.fx, 912.34567890123457);
  EXPECT_EQ(k.fy, 911.0);
  EXPECT_EQ(k.cx, 640.125);
  EXPECT_EQ(k.cy, 360.75);
  EXPECT_EQ(k.dist[0], -0.35);
  EXPECT_EQ(k.dist[1], 0.15);
  EXPECT_EQ(k.dist[2], 0.0012);
  EXPECT_EQ(k.dist[3], -0.0007);
  EXPECT_EQ(k.dist[4], -0.02);
}

TEST_F(Calibration, OpenCvXmlCalibration) {
  const CameraIntrinsics k = awkward_intrinsics();
  const std::string p = path("out_camera_data.xml");
  {
    cv::FileStorage fs(p, cv::FileStorage::WRITE);
    ASSERT_TRUE(fs.isOpened());
    fs << "image_width" << k.width << "image_height" << k.height;
    fs << "camera_matrix" << (cv::Mat_<double>(3, 3) << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1);
    fs << "distortion_coefficients"
       << (cv::Mat_<double>(1, 5) << k.dist[0], k.dist[1], k.dist[2], k.dist[3], k.dist[4]);
  }
  expect_same(read_calibration(p), k);
}

std::string opencv_yaml_with_distortion(int rows, int cols, const std::string& data) {
  return "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n"
         "  dt: d\n  data: [500., 0., 320., 0., 500., 240., 0., 0., 1.]\n"
         "distortion_coefficients: !!opencv-matrix\n  rows: " +
         std::to_string(rows) + "\n  cols: " + std::to_string(cols) + "\n  dt: d\n  data: [" + data + "]\n";
}

TEST_F(Calibration, OpenCvCoefficientCounts) {
  const CameraIntrinsics four =
      read_calibration(write("d4.yml", opencv_yaml_with_distortion(1, 4, "0.1, 0.2, 0.3, 0.4")));
  EXPECT_EQ(four.dist, (std::array<double, 5>{0.1, 0.2, 0.3, 0.4, 0.0}));
  const CameraIntrinsics eight =
      read_calibration(write("d8.yml", opencv_yaml_with_distortion(8, 1, "-0.3, 0.1, 0.001, 0.002, 0.01, 0, 0, 0")));
  EXPECT_EQ(eight.dist, (std::array<double, 5>{-0.3, 0.1, 0.001, 0.002, 0.01}));
  const CameraIntrinsics fourteen = read_calibration(
      write("d14.yml", opencv_yaml_with_distortion(1, 14, "-0.3, 0.1, 0.001, 0.002, 0.01, 0, 0, 0, 0, 0, 0, 0, 0, 0")));
  EXPECT_EQ(fourteen.dist[4], 0.01);

  const std::string rational =
      write("rational.yml", opencv_yaml_with_distortion(1, 8, "-0.3, 0.1, 0, 0, 0, 0.5, 0, 0"));
  const std::string msg = error_of(rational);
  EXPECT_THAT(msg, HasSubstr(rational));
  EXPECT_THAT(msg, HasSubstr("k4 = 0.5"));
  EXPECT_THAT(msg, HasSubstr("k1 k2 p1 p2 k3"));

  const std::string six = write("six.yml", opencv_yaml_with_distortion(1, 6, "0, 0, 0, 0, 0, 0"));
  EXPECT_THAT(error_of(six), HasSubstr("6 coefficients"));
}

TEST_F(Calibration, OrbSlam2Settings) {
  const std::string p = write("TUM1.yaml", R"(%YAML:1.0
# Camera calibration and distortion parameters (OpenCV)
Camera.fx: 517.306408
Camera.fy: 516.469215
Camera.cx: 318.643040
Camera.cy: 255.313989
Camera.k1: 0.262383
Camera.k2: -0.953104
Camera.p1: -0.005358
Camera.p2: 0.002628
Camera.k3: 1.163314
Camera.width: 640
Camera.height: 480
Camera.fps: 30.0
Camera.RGB: 1
ORBextractor.nFeatures: 1000
ORBextractor.scaleFactor: 1.2
)");
  const CameraIntrinsics k = read_calibration(p);
  EXPECT_EQ(k.fx, 517.306408);
  EXPECT_EQ(k.fy, 516.469215);
  EXPECT_EQ(k.cx, 318.643040);
  EXPECT_EQ(k.cy, 255.313989);
  EXPECT_EQ(k.dist, (std::array<double, 5>{0.262383, -0.953104, -0.005358, 0.002628, 1.163314}));
  EXPECT_EQ(k.width, 640);
  EXPECT_EQ(k.height, 480);
}

TEST_F(Calibration, OrbSlam3SettingsWithCamera1Prefix) {
  const std::string p = write("EuRoC.yaml", R"(%YAML:1.0
File.version: "1.0"
Camera.type: "PinHole"
Camera1.fx: 458.654
Camera1.fy: 457.296
Camera1.cx: 367.215
Camera1.cy: 248.375
Camera1.k1: -0.28340811
Camera1.k2: 0.07395907
Camera1.p1: 0.00019359
Camera1.p2: 1.76187114e-05
Camera.width: 752
Camera.height: 480
)");
  const CameraIntrinsics k = read_calibration(p);
  EXPECT_EQ(k.fx, 458.654);
  EXPECT_EQ(k.cy, 248.375);
  EXPECT_EQ(k.dist, (std::array<double, 5>{-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0}));
  EXPECT_EQ(k.width, 752);
  EXPECT_EQ(k.height, 480);

  const std::string fisheye = write("kb.yaml", "%YAML:1.0\nCamera.type: \"KannalaBrandt8\"\nCamera1.fx: 190.0\n");
  EXPECT_THAT(error_of(fisheye), HasSubstr("KannalaBrandt8"));
}

TEST_F(Calibration, StellaVslamNestedSettings) {
  const std::string p = write("stella.yaml", R"(Camera:
  name: "laparoscope"
  setup: "monocular"
  model: "perspective"
  fx: 458.654
  fy: 457.296
  cx: 367.215
  cy: 248.375
  k1: -0.28340811
  k2: 0.07395907
  p1: 0.00019359
  p2: 1.76187114e-05
  k3: 0.0
  fps: 20.0
  cols: 752
  rows: 480
  color_order: "Gray"
)");
  const CameraIntrinsics k = read_calibration(p);
  EXPECT_EQ(k.fx, 458.654);
  EXPECT_EQ(k.width, 752);
  EXPECT_EQ(k.height, 480);
  EXPECT_EQ(k.dist[1], 0.07395907);

  const std::string fisheye = write("fe.yaml", "Camera:\n  model: \"fisheye\"\n  fx: 1\n");
  EXPECT_THAT(error_of(fisheye), HasSubstr("fisheye"));
}

TEST_F(Calibration, FormatIsDetectedFromContentNotExtension) {
  write_ros_camera_info(path("a.xml"), awkward_intrinsics());
  expect_same(read_calibration(path("a.xml")), awkward_intrinsics());
  write_opencv_calibration(path("b.txt"), awkward_intrinsics());
  expect_same(read_calibration(path("b.txt")), awkward_intrinsics());
}

TEST_F(Calibration, MissingKeyNamesKeyAndFile) {
  std::string ros = R"(image_width: 640
camera_matrix:
  rows: 3
  cols: 3
  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
)";
  const std::string p1 = write("no_height.yaml", ros);
  std::string msg = error_of(p1);
  EXPECT_THAT(msg, HasSubstr(p1));
  EXPECT_THAT(msg, HasSubstr("image_height"));

  std::string cv_text = kOpenCvSampleYaml;
  cv_text.erase(cv_text.find("image_width: 1280\n"), std::string("image_width: 1280\n").size());
  const std::string p2 = write("no_width.yml", cv_text);
  msg = error_of(p2);
  EXPECT_THAT(msg, HasSubstr(p2));
  EXPECT_THAT(msg, HasSubstr("image_width"));

  const std::string p3 = write("no_dist.yml",
                               "%YAML:1.0\nimage_width: 640\nimage_height: 480\n"
                               "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
                               "  data: [500., 0., 320., 0., 500., 240., 0., 0., 1.]\n");
  msg = error_of(p3);
  EXPECT_THAT(msg, HasSubstr(p3));
  EXPECT_THAT(msg, HasSubstr("distortion_coefficients"));

  const std::string p4 = write("orb.yaml",
                               "%YAML:1.0\nCamera.fx: 500\nCamera.cx: 320\nCamera.cy: 240\n"
                               "Camera.k1: 0\nCamera.k2: 0\nCamera.p1: 0\nCamera.p2: 0\n"
                               "Camera.width: 640\nCamera.height: 480\n");
  msg = error_of(p4);
  EXPECT_THAT(msg, HasSubstr(p4));
  EXPECT_THAT(msg, HasSubstr("Camera.fy"));

  const std::string p5 = write("orb_size.yaml",
                               "%YAML:1.0\nCamera.fx: 500\nCamera.fy: 500\nCamera.cx: 320\n"
                               "Camera.cy: 240\nCamera.k1: 0\nCamera.k2: 0\nCamera.p1: 0\n"
                               "Camera.p2: 0\nCamera.height: 480\n");
  EXPECT_THAT(error_of(p5), HasSubstr("Camera.width"));
}

TEST_F(Calibration, NonNumericValuesAreNamed) {
  const std::string ros = write("bad.yaml", R"(image_width: 640
image_height: 480
camera_matrix:
  rows: 3
  cols: 3
  data: [500, 0, 320, 0, fivehundred, 240, 0, 0, 1]
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
)");
  std::string msg = error_of(ros);
  EXPECT_THAT(msg, HasSubstr(ros));
  EXPECT_THAT(msg, HasSubstr("fivehundred"));
  EXPECT_THAT(msg, HasSubstr("camera_matrix"));

  std::string cv_text = kOpenCvSampleYaml;
  cv_text.replace(cv_text.find("image_height: 720"), 17, "image_height: tall");
  const std::string cvp = write("bad.yml", cv_text);
  msg = error_of(cvp);
  EXPECT_THAT(msg, HasSubstr(cvp));
  EXPECT_THAT(msg, HasSubstr("image_height"));
  EXPECT_THAT(msg, HasSubstr("tall"));

  std::string cv_data = kOpenCvSampleYaml;
  cv_data.replace(cv_data.find("9.1100000000000000e+02"), 22, "oops");
  msg = error_of(write("bad_data.yml", cv_data));
  EXPECT_THAT(msg, HasSubstr("camera_matrix"));
  EXPECT_THAT(msg, HasSubstr("oops"));

  const std::string orb = write("orb.yaml", "%YAML:1.0\nCamera.fx: \"wide\"\n");
  EXPECT_THAT(error_of(orb), HasSubstr("'Camera.fx': value 'wide' is not a number"));
}

TEST_F(Calibration, WrongMatrixSizes) {
  const std::string ros_text = R"(image_width: 640
image_height: 480
camera_matrix:
  rows: 3
  cols: 4
  data: [500, 0, 320, 0, 0, 500, 240, 0, 0, 0, 1, 0]
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
)";
  std::string msg = error_of(write("k34.yaml", ros_text));
  EXPECT_THAT(msg, HasSubstr("'camera_matrix' is 3x4, expected 3x3"));

  std::string count_text = ros_text;
  count_text.replace(count_text.find("cols: 4"), 7, "cols: 3");
  msg = error_of(write("count.yaml", count_text));
  EXPECT_THAT(msg, HasSubstr("'camera_matrix' declares 3x3 but holds 12 values"));

  msg = error_of(write("k22.yml",
                       "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
                       "  rows: 2\n  cols: 2\n  dt: d\n  data: [500., 0., 0., 500.]\n"));
  EXPECT_THAT(msg, HasSubstr("'camera_matrix' is 2x2, expected 3x3"));

  EXPECT_THAT(error_of(write("skew2.yml",
                             "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
                             "  rows: 3\n  cols: 3\n  dt: d\n  data: [500., 2.5, 320., 0., 500., 240., 0., 0., 1.]\n"
                             "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n"
                             "  data: [0., 0., 0., 0., 0.]\n")),
              HasSubstr("skew"));
}

TEST_F(Calibration, RosDistortionModels) {
  const auto ros = [](const std::string& model, const std::string& cols, const std::string& data) {
    return "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
           "  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: " +
           model + "\ndistortion_coefficients:\n  rows: 1\n  cols: " + cols + "\n  data: [" + data + "]\n";
  };
  const CameraIntrinsics k =
      read_calibration(write("rat.yaml", ros("rational_polynomial", "8", "-0.2, 0.05, 0.001, 0, 0.01, 0, 0, 0")));
  EXPECT_EQ(k.dist, (std::array<double, 5>{-0.2, 0.05, 0.001, 0, 0.01}));
  EXPECT_THAT(error_of(write("rat2.yaml", ros("rational_polynomial", "8", "-0.2, 0.05, 0, 0, 0, 0, 0.3, 0"))),
              HasSubstr("k5 = 0.3"));
  EXPECT_THAT(error_of(write("eq.yaml", ros("equidistant", "4", "0.1, 0, 0, 0"))), HasSubstr("'equidistant'"));
  EXPECT_THAT(error_of(write("pb.yaml", ros("plumb_bob", "8", "0, 0, 0, 0, 0, 0, 0, 0"))), HasSubstr("at most 5"));
}

TEST_F(Calibration, InvalidValuesAreIoErrorsNamingTheFile) {
  std::string text = opencv_yaml_with_distortion(1, 5, "0, 0, 0, 0, 0");
  text.replace(text.find("image_width: 640"), 16, "image_width: -64");
  const std::string p = write("neg.yml", text);
  const std::string msg = error_of(p);
  EXPECT_THAT(msg, HasSubstr(p));
  EXPECT_THAT(msg, HasSubstr("width = -64"));
}

TEST_F(Calibration, MissingAndUnrecognisedFiles) {
  const std::string missing = path("does_not_exist.yaml");
  EXPECT_THAT(error_of(missing), HasSubstr(missing));

  const std::string other = write("notes.yaml", "title: not a calibration\nvalues: [1, 2, 3]\n");
  std::string msg = error_of(other);
  EXPECT_THAT(msg, HasSubstr(other));
  EXPECT_THAT(msg, HasSubstr("OpenCV calibration"));
  EXPECT_THAT(msg, HasSubstr("ROS camera_info"));
  EXPECT_THAT(msg, HasSubstr("ORB-SLAM"));

  const std::string kitti_like = write("calib.txt", "707.0 0 601.8 0 0 707.0 183.1 0 0 0 1 0\n");
  EXPECT_THAT(error_of(kitti_like), HasSubstr("read_kitti_calibration"));
}

TEST_F(Calibration, WritersRejectBadInputAndUnwritablePaths) {
  CameraIntrinsics bad = awkward_intrinsics();
  bad.fy = -1.0;
  EXPECT_THROW(write_opencv_calibration(path("x.yml"), bad), InputError);
  EXPECT_THROW(write_ros_camera_info(path("x.yaml"), bad), InputError);
  const std::string nowhere = path("no/such/dir/calib.yml");
  try {
    write_opencv_calibration(nowhere, awkward_intrinsics());
    ADD_FAILURE() << "wrote into a missing directory";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr(nowhere));
  }
  EXPECT_THROW(write_ros_camera_info(nowhere, awkward_intrinsics()), IoError);
}

TEST_F(Calibration, TextLayouts) {
  const std::string labelled = write("calib_official.txt",
                                     "P0: 7.070912e+02 0 6.018873e+02 0 0 7.070912e+02 1.831104e+02 0 0 0 1 0\n"
                                     "P1: 7.070912e+02 0 6.018873e+02 -3.798145e+02 0 7.070912e+02 1.831104e+02 0 0 0 "
                                     "1 0\n");
  const CameraIntrinsics k = read_kitti_calibration(labelled, 1226, 370);
  EXPECT_EQ(k.fx, 707.0912);
  EXPECT_EQ(k.fy, 707.0912);
  EXPECT_EQ(k.cx, 601.8873);
  EXPECT_EQ(k.cy, 183.1104);
  EXPECT_FALSE(k.has_distortion());

  const std::string short_line = write("short.txt", "P0: 7.07e+02 0 6.01e+02 0 0 7.07e+02 1.83e+02 0 0 0 1\n");
  EXPECT_THAT(std::string([&] {
                try {
                  read_kitti_calibration(short_line, 1226, 370);
                } catch (const IoError& e) {
                  return std::string(e.what());
                }
                return std::string();
              }()),
              HasSubstr("found 11"));

  const std::string four = write("intr.txt", "677.171 677.171\n872.127 471.918\n");
  const CameraIntrinsics f = read_fxfycxcy(four, 1920, 1080);
  EXPECT_EQ(f.fx, 677.171);
  EXPECT_EQ(f.cy, 471.918);
  const std::string bad = write("bad.txt", "677.171 677.171 872.127 4x1.918\n");
  try {
    read_fxfycxcy(bad, 1920, 1080);
    ADD_FAILURE() << "accepted a non-number";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr(bad));
    EXPECT_THAT(e.what(), HasSubstr("'4x1.918' is not a number"));
  }
  EXPECT_THROW(read_fxfycxcy(write("three.txt", "1 2 3"), 1920, 1080), IoError);
  EXPECT_THROW(read_fxfycxcy(four, 0, 1080), IoError);

  const std::string intr = write("i.txt", "400 0 160\n0 410 120\n0 0 1\n");
  const std::string dist4 = write("d.txt", "-0.3 0.1 0.001 0.002\n");
  const CameraIntrinsics h = read_hamlyn_calibration(intr, dist4, 320, 240);
  EXPECT_EQ(h.fy, 410.0);
  EXPECT_EQ(h.dist, (std::array<double, 5>{-0.3, 0.1, 0.001, 0.002, 0.0}));
  EXPECT_THROW(read_hamlyn_calibration(write("i8.txt", "400 0 160\n0 410 120\n0 0\n"), dist4, 320, 240), IoError);
  EXPECT_THROW(read_hamlyn_calibration(intr, write("d3.txt", "0 0 0\n"), 320, 240), IoError);
}

// Real data: a missing data directory is a failure, not a skip.
std::string data_file(const std::string& rel) {
  const fs::path p = fs::path(QDSLAM_DATA_DIR) / rel;
  if (!fs::exists(p)) {
    ADD_FAILURE() << "real test data missing: " << p << " (QDSLAM_DATA_DIR=" << QDSLAM_DATA_DIR << ")";
  }
  return p.string();
}

TEST(CalibrationRealData, Kitti06) {
  const std::string p = data_file("kitti06_frames0-50/calib.txt");
  ASSERT_TRUE(fs::exists(p));
  const CameraIntrinsics k = read_kitti_calibration(p, 1226, 370);
  EXPECT_EQ(k.width, 1226);
  EXPECT_EQ(k.height, 370);
  EXPECT_DOUBLE_EQ(k.fx, 707.0912);
  EXPECT_DOUBLE_EQ(k.fy, 707.0912);
  EXPECT_DOUBLE_EQ(k.cx, 601.8873);
  EXPECT_DOUBLE_EQ(k.cy, 183.1104);
  EXPECT_FALSE(k.has_distortion());
}

TEST(CalibrationRealData, HamlynHeartPhantomLeft) {
  const std::string intr = data_file("hamlyn_heart_phantom_pair/src/calib.left.intrinsic.txt");
  const std::string dist = data_file("hamlyn_heart_phantom_pair/src/calib.left.distortion.txt");
  ASSERT_TRUE(fs::exists(intr) && fs::exists(dist));
  const CameraIntrinsics k = read_hamlyn_calibration(intr, dist, 360, 288);
  EXPECT_NEAR(k.fx, 391.656525, 1e-9);
  EXPECT_NEAR(k.fy, 426.835144, 1e-9);
  EXPECT_NEAR(k.cx, 165.964371, 1e-9);
  EXPECT_NEAR(k.cy, 154.498138, 1e-9);
  EXPECT_EQ(k.width, 360);
  EXPECT_EQ(k.height, 288);
  EXPECT_FALSE(k.has_distortion());
}

TEST(CalibrationRealData, SinusEndoscopy) {
  const std::string p = data_file("sinus_endoscopy_liu_seg13/frames/camera_intrinsics_per_view");
  ASSERT_TRUE(fs::exists(p));
  const CameraIntrinsics k = read_fxfycxcy(p, 1920, 1080);
  EXPECT_DOUBLE_EQ(k.fx, 677.171);
  EXPECT_DOUBLE_EQ(k.fy, 677.171);
  EXPECT_DOUBLE_EQ(k.cx, 872.127);
  EXPECT_DOUBLE_EQ(k.cy, 471.918);
  EXPECT_EQ(k.width, 1920);
  EXPECT_EQ(k.height, 1080);
}

}  // namespace
}  // namespace qdslam
