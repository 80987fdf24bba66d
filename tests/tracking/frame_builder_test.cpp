// FrameBuilder: the pre-processing masks it receives are read-only and may be shared between
// frames (Preprocessor's one all-255 mask for frames entirely in view); a data set's own mask is
// combined into a new buffer, never written into the shared one. Without densification frames keep
// no images, only what tracking needs and the colour at each keypoint.
#include "core/tracking/frame_builder.hpp"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "dense/dense_test_scene.hpp"

namespace qdslam {
namespace {

cv::Mat textured(int width, int height) {
  cv::Mat img(height, width, CV_8UC3);
  cv::RNG rng(11);
  rng.fill(img, cv::RNG::UNIFORM, cv::Scalar(40, 50, 120), cv::Scalar(120, 140, 210));
  cv::GaussianBlur(img, img, cv::Size(3, 3), 0.8);
  return img;
}

TEST(FrameBuilder, ADataSetMaskNeverChangesTheSharedFullViewMask) {
  const FrameBuilder builder(PreprocessConfig{}, FeatureConfig{}, PinholeCamera(test::test_intrinsics(160, 120, 150.0)));
  const cv::Mat img = textured(160, 120);
  const FrameDataPtr a = builder.build(img, 0, 0.0, {});
  const FrameDataPtr b = builder.build(img, 1, 0.1, {});
  ASSERT_EQ(cv::countNonZero(a->valid_mask), 160 * 120);
  EXPECT_EQ(a->valid_mask.data, b->valid_mask.data) << "frames entirely in view share one mask";

  cv::Mat left_half(120, 160, CV_8UC1, cv::Scalar(0));
  left_half(cv::Rect(0, 0, 80, 120)).setTo(255);
  const FrameDataPtr c = builder.build(img, 2, 0.2, left_half);
  EXPECT_EQ(cv::countNonZero(c->valid_mask), 80 * 120);
  EXPECT_NE(c->valid_mask.data, a->valid_mask.data);
  EXPECT_EQ(cv::countNonZero(a->valid_mask), 160 * 120) << "the shared mask was written into";
  for (const auto& kp : c->keypoints) EXPECT_LT(kp.pt.x, 80.0f);
}

TEST(FrameBuilder, WithoutImagesKeepsFeaturesThumbnailAndKeypointColours) {
  const PinholeCamera cam(test::test_intrinsics(160, 120, 150.0));
  const FrameBuilder keeping(PreprocessConfig{}, FeatureConfig{}, cam, true);
  const FrameBuilder dropping(PreprocessConfig{}, FeatureConfig{}, cam, false);
  const cv::Mat img = textured(160, 120);
  const FrameDataPtr full = keeping.build(img, 0, 0.0, {});
  const FrameDataPtr lean = dropping.build(img, 0, 0.0, {});
  EXPECT_FALSE(full->gray.empty());
  EXPECT_FALSE(full->color.empty());
  EXPECT_TRUE(lean->gray.empty());
  EXPECT_TRUE(lean->valid_mask.empty());
  EXPECT_TRUE(lean->color.empty());
  // The same features either way, and the relocalisation thumbnail.
  ASSERT_GT(lean->size(), 50u);
  ASSERT_EQ(lean->size(), full->size());
  EXPECT_EQ(cv::norm(lean->descriptors, full->descriptors, cv::NORM_HAMMING), 0.0);
  EXPECT_NEAR(thumbnail_similarity(lean->thumbnail, full->thumbnail), 1.0, 1e-6);
  // One colour per keypoint, the image's pixel there.
  ASSERT_EQ(lean->keypoint_colors.size(), lean->size());
  for (std::size_t i = 0; i < lean->size(); ++i) {
    const cv::Point p(cvRound(lean->keypoints[i].pt.x), cvRound(lean->keypoints[i].pt.y));
    EXPECT_EQ(lean->keypoint_colors[i], img.at<cv::Vec3b>(p)) << "keypoint " << i;
  }
  // A grey source has no colours.
  cv::Mat grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  EXPECT_TRUE(dropping.build(grey, 1, 0.1, {})->keypoint_colors.empty());
}

}  // namespace
}  // namespace qdslam
