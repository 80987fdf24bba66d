// Field-of-view mask on a real sinus-endoscopy frame, against the data set's own valid-pixel mask.
#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "core/image/preprocess.hpp"

namespace qdslam {
namespace {

TEST(PreprocessRealData, SinusFieldOfViewMatchesTheDataSetMask) {
  const std::filesystem::path dir = std::filesystem::path(QDSLAM_DATA_DIR) / "sinus_endoscopy_liu_seg13/frames";
  const std::string frame_path = (dir / "00004584.jpg").string();
  const std::string mask_path = (dir / "undistorted_mask.bmp").string();
  ASSERT_TRUE(std::filesystem::exists(frame_path)) << "real test data missing: " << frame_path;
  ASSERT_TRUE(std::filesystem::exists(mask_path)) << "real test data missing: " << mask_path;
  const cv::Mat frame = cv::imread(frame_path, cv::IMREAD_COLOR);
  const cv::Mat reference = cv::imread(mask_path, cv::IMREAD_GRAYSCALE) > 127;
  ASSERT_FALSE(frame.empty()) << frame_path;
  ASSERT_EQ(frame.size(), cv::Size(1920, 1080));
  ASSERT_EQ(reference.size(), frame.size());

  const PreprocessConfig cfg;  // defaults: the data set's mask excludes the dark rim too
  const PreprocessedFrame f = Preprocessor(cfg).process(frame);
  const double inter = cv::countNonZero(f.fov_mask & reference);
  const double uni = cv::countNonZero(f.fov_mask | reference);
  const double iou = inter / uni;
  RecordProperty("fov_iou", std::to_string(iou));
  // Measured 0.990 with the default threshold 12 and erosion 8 px.
  EXPECT_GT(iou, 0.98) << "IoU of fov_mask with undistorted_mask.bmp: " << iou;

  // The bright highlight on the turbinate (centre of the frame, around pixel (939, 615)) is
  // masked, and the specular mask stays a small part of the view.
  EXPECT_GT(cv::countNonZero(f.specular_mask(cv::Rect(904, 577, 66, 75))), 2500);
  const double specular_fraction = cv::countNonZero(f.specular_mask & f.fov_mask) / inter;
  EXPECT_GT(specular_fraction, 0.001);
  EXPECT_LT(specular_fraction, 0.2);
}

}  // namespace
}  // namespace qdslam
