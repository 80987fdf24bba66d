// Frame sources on small data sets made in a temp dir: the synthetic, TUM, KITTI and video
// layouts, auto-detection, ground-truth association and the errors for broken inputs.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.hpp"
#include "core/io/calibration.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/tum.hpp"
#include "temp_dir.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

cv::Mat test_image(int i, cv::Size size = {64, 48}) {
  cv::Mat img(size, CV_8UC3, cv::Scalar(10 * i, 255 - 10 * i, 100));
  cv::circle(img, {size.width / 2, size.height / 2}, 5 + i, cv::Scalar(255, 255, 255), -1);
  return img;
}

void write_image(const fs::path& p, const cv::Mat& img) {
  fs::create_directories(p.parent_path());
  ASSERT_TRUE(cv::imwrite(p.string(), img)) << p;
}

SE3d pose(int i) {
  SE3d T = SE3d::Identity();
  T.translation() = Eigen::Vector3d(0.1 * i, -0.2 * i, 1.0 + i);
  T.linear() = Eigen::AngleAxisd(0.05 * i, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return T;
}

CameraIntrinsics intrinsics(int w = 64, int h = 48) {
  CameraIntrinsics k;
  k.width = w;
  k.height = h;
  k.fx = 50;
  k.fy = 51;
  k.cx = 32;
  k.cy = 24;
  return k;
}

std::vector<Frame> read_all(FrameSource& src) {
  std::vector<Frame> out;
  while (auto f = src.next()) out.push_back(std::move(*f));
  return out;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const IoError& e) {
    return e.what();
  }
  return "no error";
}

// The synthetic generator's layout.
void make_synth(const test::TempDir& dir, int frames, int poses) {
  Trajectory gt;
  for (int i = 0; i < frames; ++i) write_image(dir.path() / "frames" / cv::format("%06d.png", i), test_image(i));
  for (int i = 0; i < poses; ++i) gt.push_back({0.5 + i / 25.0, pose(i)});
  write_tum(dir.file("groundtruth.tum"), gt);
  write_opencv_calibration(dir.file("calibration.yaml"), intrinsics());
}

TEST(FrameSource, ParsesFormatNames) {
  EXPECT_EQ(parse_dataset_format("auto"), DatasetFormat::kAuto);
  EXPECT_EQ(parse_dataset_format("synth"), DatasetFormat::kSynth);
  EXPECT_EQ(parse_dataset_format("TUM"), DatasetFormat::kTum);
  EXPECT_EQ(parse_dataset_format("kitti"), DatasetFormat::kKitti);
  EXPECT_EQ(parse_dataset_format("video"), DatasetFormat::kVideo);
  try {
    parse_dataset_format("euroc");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("euroc"));
    EXPECT_THAT(e.what(), HasSubstr("auto, synth, tum, kitti, video"));
  }
}

TEST(FrameSource, SynthLayout) {
  test::TempDir dir;
  make_synth(dir, 5, 5);
  auto src = open_dataset(dir.path().string());
  ASSERT_EQ(src->size(), 5u);
  ASSERT_TRUE(src->calibration());
  EXPECT_DOUBLE_EQ(src->calibration()->fx, 50);
  EXPECT_NEAR(src->fps(), 25.0, 1e-6);
  EXPECT_THAT(src->description(), HasSubstr("synthetic"));
  const auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    const Frame& f = frames[static_cast<std::size_t>(i)];
    EXPECT_EQ(f.index, static_cast<std::size_t>(i));
    EXPECT_NEAR(f.timestamp, 0.5 + i / 25.0, 1e-6);
    EXPECT_EQ(f.name, cv::format("%06d.png", i));
    ASSERT_EQ(f.image.type(), CV_8UC3);
    EXPECT_EQ(cv::norm(f.image, test_image(i), cv::NORM_INF), 0.0);  // PNG is lossless
    ASSERT_TRUE(f.T_w_c_gt);
    EXPECT_LT((f.T_w_c_gt->matrix() - pose(i).matrix()).norm(), 1e-8);
  }
  EXPECT_FALSE(src->next());
}

TEST(FrameSource, SynthCountMismatchSaysBothCounts) {
  test::TempDir dir;
  make_synth(dir, 5, 4);
  const std::string msg = error_of([&] { open_dataset(dir.path().string()); });
  EXPECT_THAT(msg, HasSubstr("5 frames"));
  EXPECT_THAT(msg, HasSubstr("4 poses"));
}

TEST(FrameSource, TumLayoutWithRgbTxtAssociatesByTime) {
  test::TempDir dir;
  std::string rgb = "# timestamp filename\n";
  Trajectory gt;
  for (int i = 0; i < 4; ++i) {
    const double t = 1305031102.175304 + 0.033 * i;
    const std::string name = cv::format("rgb/%.6f.png", t);
    write_image(dir.path() / name, test_image(i));
    rgb += cv::format("%.6f %s\n", t, name.c_str());
    // Frame 2 has no pose within 20 ms.
    if (i != 2) gt.push_back({t + 0.004, pose(i)});
  }
  gt.push_back({1305031102.175304 + 0.033 * 2 + 0.05, pose(9)});
  dir.write("rgb.txt", rgb);
  write_tum(dir.file("groundtruth.txt"), gt);
  auto src = open_dataset(dir.path().string(), DatasetFormat::kAuto);
  ASSERT_EQ(src->size(), 4u);
  EXPECT_NEAR(src->fps(), 1 / 0.033, 1e-3);
  const auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 4u);
  EXPECT_NEAR(frames[3].timestamp, 1305031102.175304 + 0.099, 1e-6);
  ASSERT_TRUE(frames[1].T_w_c_gt);
  EXPECT_LT((frames[1].T_w_c_gt->matrix() - pose(1).matrix()).norm(), 1e-8);
  EXPECT_FALSE(frames[2].T_w_c_gt);
  ASSERT_TRUE(frames[3].T_w_c_gt);
  EXPECT_LT((frames[3].T_w_c_gt->matrix() - pose(3).matrix()).norm(), 1e-8);
  EXPECT_FALSE(src->calibration());
  EXPECT_TRUE(src->fov_mask().empty());
}

TEST(FrameSource, RgbTxtNamingAMissingImageIsAnError) {
  test::TempDir dir;
  write_image(dir.path() / "rgb" / "1.png", test_image(0));
  dir.write("rgb.txt", "1.0 rgb/1.png\n2.0 rgb/2.png\n");
  const std::string msg = error_of([&] { open_dataset(dir.path().string(), DatasetFormat::kTum); });
  EXPECT_THAT(msg, HasSubstr("rgb.txt: line 2"));
  EXPECT_THAT(msg, HasSubstr("2.png"));
}

TEST(FrameSource, NumericStemsAssociateWithFrameNumbers) {
  // The sinus layout: frames/00000010.jpg ..., poses "10 tx ty ..." keyed by frame number.
  // Equal counts but one pose missing and one extra, so order association would be wrong.
  test::TempDir dir;
  for (int i = 10; i < 15; ++i) write_image(dir.path() / "frames" / cv::format("%08d.jpg", i), test_image(i - 10));
  Trajectory gt;
  for (int i : {10, 11, 13, 14, 99}) gt.push_back({static_cast<double>(i), pose(i)});
  write_tum(dir.file("poses_tum_format.txt"), gt);
  dir.write("frames/camera_intrinsics_per_view", "50\n51\n32\n24\n");
  cv::Mat mask(48, 64, CV_8UC1, cv::Scalar(0));
  cv::circle(mask, {32, 24}, 20, cv::Scalar(255), -1);
  write_image(dir.path() / "frames" / "undistorted_mask.bmp", mask);
  auto src = open_dataset(dir.path().string());
  ASSERT_EQ(src->size(), 5u);  // the mask is not a frame
  ASSERT_TRUE(src->calibration());
  EXPECT_DOUBLE_EQ(src->calibration()->fy, 51);
  EXPECT_EQ(src->calibration()->width, 64);
  const cv::Mat m = src->fov_mask();
  ASSERT_FALSE(m.empty());
  EXPECT_EQ(m.size(), cv::Size(64, 48));
  EXPECT_EQ(m.at<std::uint8_t>(24, 32), 255);
  EXPECT_EQ(m.at<std::uint8_t>(0, 0), 0);
  const auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 5u);
  EXPECT_DOUBLE_EQ(frames[3].timestamp, 13.0);
  ASSERT_TRUE(frames[3].T_w_c_gt);
  EXPECT_LT((frames[3].T_w_c_gt->matrix() - pose(13).matrix()).norm(), 1e-8);
  EXPECT_FALSE(frames[2].T_w_c_gt);
  EXPECT_EQ(frames[0].image.size(), cv::Size(64, 48));
}

TEST(FrameSource, PlainFolderAndOrderAssociation) {
  test::TempDir dir;
  for (const char* n : {"b.png", "a.png", "c.png"}) write_image(dir.path() / n, test_image(n[0] - 'a'));
  {
    auto src = open_dataset(dir.path().string());
    EXPECT_DOUBLE_EQ(src->fps(), 30.0);
    const auto frames = read_all(*src);
    ASSERT_EQ(frames.size(), 3u);
    EXPECT_EQ(frames[0].name, "a.png");
    EXPECT_DOUBLE_EQ(frames[2].timestamp, 2.0 / 30.0);
    EXPECT_FALSE(frames[0].T_w_c_gt);
  }
  write_tum(dir.file("groundtruth.tum"), {{5.0, pose(0)}, {5.1, pose(1)}, {5.2, pose(2)}});
  // No frames/ subfolder, so this is a TUM folder (with a ground truth matched by order).
  auto src = open_dataset(dir.path().string());
  const auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_DOUBLE_EQ(frames[1].timestamp, 5.1);
  ASSERT_TRUE(frames[2].T_w_c_gt);
  EXPECT_LT((frames[2].T_w_c_gt->matrix() - pose(2).matrix()).norm(), 1e-8);
}

TEST(FrameSource, CorruptImageIsAnErrorNamingTheFile) {
  test::TempDir dir;
  write_image(dir.path() / "000000.png", test_image(0));
  dir.write("000001.png", std::string("\x89PNG\r\n\x1a\n", 8) + "this is not image data");
  auto src = open_dataset(dir.path().string());
  ASSERT_EQ(src->size(), 2u);
  ASSERT_TRUE(src->next());
  EXPECT_THAT(error_of([&] { src->next(); }), HasSubstr("000001.png"));
}

TEST(FrameSource, SkippedFramesAreNotRead) {
  // A skipped frame is passed unread (its damage goes unnoticed), the next one keeps its index, and
  // the size check starts at the first frame decoded.
  test::TempDir dir;
  write_image(dir.path() / "000000.png", test_image(0));
  dir.write("000001.png", std::string("\x89PNG\r\n\x1a\n", 8) + "this is not image data");
  write_image(dir.path() / "000002.png", test_image(2, {32, 16}));
  write_image(dir.path() / "000003.png", test_image(3));
  auto src = open_dataset(dir.path().string());
  ASSERT_EQ(src->size(), 4u);
  EXPECT_EQ(skip_frames(*src, 2), 2u);
  auto f = src->next();
  ASSERT_TRUE(f);
  EXPECT_EQ(f->index, 2u);
  EXPECT_EQ(cv::norm(f->image, test_image(2, {32, 16}), cv::NORM_INF), 0.0);
  EXPECT_THAT(error_of([&] { src->next(); }), HasSubstr("but the sequence started at 32x16"));
  EXPECT_TRUE(src->skip());
  EXPECT_FALSE(src->skip());
  EXPECT_EQ(skip_frames(*open_dataset(dir.path().string()), 10), 4u);
}

TEST(FrameSource, KittiLayout) {
  test::TempDir dir;
  for (int i = 0; i < 3; ++i) {
    cv::Mat grey;
    cv::cvtColor(test_image(i, {80, 30}), grey, cv::COLOR_BGR2GRAY);
    write_image(dir.path() / "image_0" / cv::format("%06d.png", i), grey);
  }
  std::string poses;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Matrix4d m = pose(i).matrix();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) poses += cv::format("%.12e ", m(r, c));
    poses += "\n";
  }
  dir.write("poses.txt", poses);
  dir.write("calib.txt", "P0: 70 0 40 0 0 70 15 0 0 0 1 0\nP1: 70 0 40 -38 0 70 15 0 0 0 1 0\n");
  dir.write("times.txt", "0.0\n0.103\n0.207\n");
  auto src = open_dataset(dir.path().string());
  ASSERT_EQ(src->size(), 3u);
  ASSERT_TRUE(src->calibration());
  EXPECT_DOUBLE_EQ(src->calibration()->fx, 70);
  EXPECT_EQ(src->calibration()->width, 80);
  EXPECT_EQ(src->calibration()->height, 30);
  const auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_EQ(frames[1].image.type(), CV_8UC1);
  EXPECT_DOUBLE_EQ(frames[2].timestamp, 0.207);
  ASSERT_TRUE(frames[2].T_w_c_gt);
  EXPECT_LT((frames[2].T_w_c_gt->matrix() - pose(2).matrix()).norm(), 1e-8);

  dir.write("poses.txt", poses + poses);  // 6 poses for frames 0..2: rows by frame number still work
  EXPECT_EQ(open_dataset(dir.path().string())->size(), 3u);
  fs::rename(dir.path() / "image_0" / "000002.png", dir.path() / "image_0" / "frame.png");
  dir.write("poses.txt", poses + poses);
  const std::string msg = error_of([&] { open_dataset(dir.path().string(), DatasetFormat::kKitti); });
  EXPECT_THAT(msg, HasSubstr("6 poses but 3 images"));
}

TEST(FrameSource, VideoRoundTrip) {
  test::TempDir dir;
  const std::string path = dir.file("clip.avi");
  const cv::Size size(64, 48);
  {
    cv::VideoWriter writer(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 25.0, size, true);
    ASSERT_TRUE(writer.isOpened()) << "OpenCV cannot write MJPG AVI";
    for (int i = 0; i < 12; ++i) writer.write(test_image(i, size));
  }
  {
    // Skipping grabs frames without converting them; the next one is the one after.
    auto src = open_dataset(path);
    EXPECT_EQ(skip_frames(*src, 5), 5u);
    const auto f = src->next();
    ASSERT_TRUE(f);
    EXPECT_EQ(f->index, 5u);
    EXPECT_NEAR(f->timestamp, 5 / 25.0, 1e-9);
    EXPECT_NEAR(cv::mean(f->image)[0], cv::mean(test_image(5, size))[0], 6.0);
    EXPECT_EQ(skip_frames(*src, 100), 6u);
  }
  auto src = open_dataset(path);
  EXPECT_EQ(src->size(), 12u);
  EXPECT_NEAR(src->fps(), 25.0, 1e-6);
  EXPECT_THAT(src->description(), HasSubstr("clip.avi"));
  const auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 12u);
  for (int i = 0; i < 12; ++i) {
    const Frame& f = frames[static_cast<std::size_t>(i)];
    ASSERT_EQ(f.image.size(), size);
    ASSERT_EQ(f.image.type(), CV_8UC3);
    EXPECT_NEAR(f.timestamp, i / 25.0, 1e-9);
    // Lossy but close: the mean colour matches the frame that was written.
    const cv::Scalar got = cv::mean(f.image), want = cv::mean(test_image(i, size));
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(got[c], want[c], 6.0) << "frame " << i << " channel " << c;
  }
}

TEST(FrameSource, BadPathsAreIoErrorsNamingThePath) {
  test::TempDir dir;
  EXPECT_THAT(error_of([&] { open_dataset(dir.file("nothing-here")); }), HasSubstr("nothing-here"));
  const std::string text = dir.write("notes.txt", "not a video");
  EXPECT_THAT(error_of([&] { open_dataset(text); }), HasSubstr("notes.txt"));
  fs::create_directories(dir.path() / "empty");
  EXPECT_THAT(error_of([&] { open_dataset(dir.file("empty")); }), HasSubstr("empty"));
  EXPECT_THAT(error_of([&] { open_dataset(dir.file("empty"), DatasetFormat::kSynth); }), HasSubstr("frames"));
  EXPECT_THAT(error_of([&] { open_dataset(dir.file("empty"), DatasetFormat::kVideo); }), HasSubstr("directory"));
}

}  // namespace
}  // namespace qdslam
