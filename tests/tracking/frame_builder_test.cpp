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

// Tracking's builder defers a frame's densification masks (FrameData::view_mask holds what they
// need); with_densification_masks() then gives the masks a builder makes at once, in a copy with
// the same features, narrowed by the data set's mask; the deferred frame itself is unchanged. A
// builder that keeps no images has nothing to defer.
TEST(FrameBuilder, DeferredDensificationMasksAreTheOnesMadeAtOnce) {
  const PinholeCamera cam(test::test_intrinsics(160, 120, 150.0));
  const FrameBuilder at_once(PreprocessConfig{}, FeatureConfig{}, cam, true, false);
  const FrameBuilder deferring(PreprocessConfig{}, FeatureConfig{}, cam, true, true);
  const FrameBuilder lean(PreprocessConfig{}, FeatureConfig{}, cam, false, true);
  cv::Mat img = textured(160, 120);
  cv::line(img, {0, 100}, {90, 60}, cv::Scalar(128, 130, 132), 14);      // an instrument
  cv::circle(img, {120, 30}, 5, cv::Scalar(250, 250, 250), cv::FILLED);  // a highlight
  cv::Mat top(120, 160, CV_8UC1, cv::Scalar(255));
  top(cv::Rect(0, 0, 160, 20)).setTo(0);  // the data set's mask
  const FrameDataPtr direct = at_once.build(img, 0, 0.0, top);
  const FrameDataPtr deferred = deferring.build(img, 0, 0.0, top);
  ASSERT_FALSE(direct->valid_mask.empty());
  ASSERT_FALSE(direct->instrument_mask.empty());
  EXPECT_TRUE(direct->view_mask.empty());
  EXPECT_TRUE(deferred->valid_mask.empty());
  EXPECT_TRUE(deferred->instrument_mask.empty());
  ASSERT_FALSE(deferred->view_mask.empty());
  EXPECT_EQ(cv::countNonZero(deferred->view_mask), 160 * 100);

  const FrameDataPtr made = deferring.with_densification_masks(deferred);
  ASSERT_NE(made, deferred);
  EXPECT_EQ(cv::countNonZero(made->valid_mask != direct->valid_mask), 0);
  EXPECT_EQ(cv::countNonZero(made->instrument_mask != direct->instrument_mask), 0);
  EXPECT_EQ(cv::countNonZero(made->valid_mask(cv::Rect(0, 0, 160, 20))), 0) << "the data set's mask";
  EXPECT_LT(cv::countNonZero(made->valid_mask), 160 * 100) << "the instrument and the highlight";
  EXPECT_TRUE(made->view_mask.empty());
  EXPECT_FALSE(deferred->view_mask.empty()) << "the deferred frame was changed";
  ASSERT_EQ(made->size(), direct->size());
  EXPECT_EQ(cv::norm(made->descriptors, direct->descriptors, cv::NORM_HAMMING), 0.0);
  EXPECT_EQ(made->gray.data, deferred->gray.data) << "the images are shared, not copied";
  // Nothing left to make: the frame itself.
  EXPECT_EQ(deferring.with_densification_masks(made), made);
  EXPECT_EQ(at_once.with_densification_masks(direct), direct);
  const FrameDataPtr lean_frame = lean.build(img, 0, 0.0, top);
  EXPECT_TRUE(lean_frame->view_mask.empty());
  EXPECT_EQ(lean.with_densification_masks(lean_frame), lean_frame);
  // A BGRA source keeps its colour as BGR.
  cv::Mat bgra;
  cv::cvtColor(img, bgra, cv::COLOR_BGR2BGRA);
  const FrameDataPtr from_bgra = deferring.with_densification_masks(deferring.build(bgra, 1, 0.1, top));
  ASSERT_EQ(from_bgra->color.type(), CV_8UC3);
  EXPECT_EQ(cv::countNonZero(from_bgra->valid_mask != direct->valid_mask), 0);
}

}  // namespace
}  // namespace qdslam
