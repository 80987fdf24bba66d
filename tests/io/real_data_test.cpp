// Smoke tests on the shipped real data sets (QDSLAM_DATA_DIR): KITTI 06, the sinus endoscopy
// segment and the Hamlyn stereo pair load through the public io API with the right sizes,
// ground truth and calibration. They fail (never skip) when the data are missing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "core/io/frame_source.hpp"
#include "core/io/ply.hpp"
#include "core/io/stereo_pair.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;

std::string data_path(const std::string& name) {
  const fs::path p = fs::path(QDSLAM_DATA_DIR) / name;
  EXPECT_TRUE(fs::exists(p)) << "real data missing: " << p
                             << " (QDSLAM_DATA_DIR must point at the shared data folder)";
  return p.string();
}

TEST(RealData, Kitti06) {
  const std::string dir = data_path("kitti06_frames0-50");
  ASSERT_TRUE(fs::is_directory(dir));
  auto src = open_dataset(dir);
  ASSERT_EQ(src->size(), 51u);
  ASSERT_TRUE(src->calibration());
  EXPECT_NEAR(src->calibration()->fx, 707.0912, 1e-9);
  EXPECT_NEAR(src->calibration()->cx, 601.8873, 1e-9);
  EXPECT_EQ(src->calibration()->width, 1226);
  EXPECT_EQ(src->calibration()->height, 370);
  EXPECT_NEAR(src->fps(), 10.0, 1e-9);
  std::size_t n = 0, with_gt = 0;
  while (auto f = src->next()) {
    ASSERT_EQ(f->image.cols, 1226);
    ASSERT_EQ(f->image.rows, 370);
    ASSERT_TRUE(f->image.type() == CV_8UC1 || f->image.type() == CV_8UC3);
    if (f->T_w_c_gt) ++with_gt;
    if (f->index == 0) {
      ASSERT_TRUE(f->T_w_c_gt);
      EXPECT_TRUE(f->T_w_c_gt->isApprox(SE3d::Identity(), 1e-9));
    }
    if (f->index == 1) {
      ASSERT_TRUE(f->T_w_c_gt);
      EXPECT_NEAR(f->T_w_c_gt->translation().z(), 1.198998, 1e-9);
      EXPECT_NEAR(f->T_w_c_gt->translation().x(), -1.401751e-02, 1e-9);
      EXPECT_NEAR(f->timestamp, 0.1, 1e-12);
    }
    ++n;
  }
  EXPECT_EQ(n, 51u);
  EXPECT_EQ(with_gt, 51u);
}

TEST(RealData, SinusEndoscopy) {
  const std::string dir = data_path("sinus_endoscopy_liu_seg13");
  ASSERT_TRUE(fs::is_directory(dir));
  auto src = open_dataset(dir);
  ASSERT_EQ(src->size(), 35u);
  ASSERT_TRUE(src->calibration());
  EXPECT_NEAR(src->calibration()->fx, 677.171, 1e-9);
  EXPECT_NEAR(src->calibration()->cy, 471.918, 1e-9);
  EXPECT_EQ(src->calibration()->width, 1920);
  const cv::Mat mask = src->fov_mask();
  ASSERT_FALSE(mask.empty());
  EXPECT_EQ(mask.size(), cv::Size(1920, 1080));
  const double inside = cv::countNonZero(mask) / static_cast<double>(mask.total());
  EXPECT_GT(inside, 0.3);  // a circular field of view, neither empty nor the whole frame
  EXPECT_LT(inside, 0.95);
  std::size_t n = 0;
  while (auto f = src->next()) {
    ASSERT_EQ(f->image.size(), cv::Size(1920, 1080));
    ASSERT_EQ(f->image.type(), CV_8UC3);
    ASSERT_TRUE(f->T_w_c_gt) << f->name;
    EXPECT_DOUBLE_EQ(f->timestamp, 4584.0 + static_cast<double>(f->index)) << f->name;
    if (f->index == 0) {
      EXPECT_EQ(f->name, "00004584.jpg");
      EXPECT_LT((f->T_w_c_gt->translation() - Eigen::Vector3d(-0.00588372, -0.0245542, -0.0262863)).norm(), 1e-9);
    }
    ++n;
  }
  EXPECT_EQ(n, 35u);

  // The SfM points: a PCL-written ASCII PLY with an extra 'camera' element after the vertices.
  const PointCloud sparse = read_ply_cloud(dir + "/frames/structure.ply");
  ASSERT_EQ(sparse.size(), 570u);
  EXPECT_EQ(sparse.points[0], Eigen::Vector3f(-0.51611453f, 0.59833932f, 1.7286849f));
  EXPECT_TRUE(sparse.scalars.empty());
}

TEST(RealData, HamlynStereoPair) {
  const std::string dir = data_path("hamlyn_heart_phantom_pair");
  ASSERT_TRUE(fs::is_directory(dir));
  const StereoPair pair = load_hamlyn_pair(dir);
  EXPECT_EQ(pair.left.size(), cv::Size(360, 288));
  EXPECT_EQ(pair.right.size(), cv::Size(360, 288));
  EXPECT_EQ(pair.left.type(), CV_8UC3);
  EXPECT_THAT(pair.left_path, ::testing::HasSubstr("_L_"));
  EXPECT_NEAR(pair.left_intrinsics.fx, 391.656525, 1e-9);
  EXPECT_NEAR(pair.right_intrinsics.cx, 190.896454, 1e-9);
  EXPECT_EQ(pair.left_intrinsics.width, 360);
  EXPECT_NEAR(pair.T_r_l.translation().x(), -5.520739, 1e-9);
  EXPECT_NEAR(pair.T_r_l.translation().norm(), 5.52, 0.01);  // baseline in mm
  const Eigen::Matrix3d R = pair.T_r_l.linear();
  EXPECT_NEAR((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
  ASSERT_FALSE(pair.mask.empty());
  EXPECT_EQ(pair.mask.size(), pair.left.size());
}

}  // namespace
}  // namespace qdslam
