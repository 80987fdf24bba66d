// score_mask: the instrument pixels a predicted mask covers and what it takes beyond the margin
// around them, on masks whose counts are known.
#include "core/eval/mask_eval.hpp"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

TEST(MaskScore, CountsCoveredTruthAndWhatLiesBeyondTheMargin) {
  cv::Mat truth(100, 200, CV_8UC1, cv::Scalar(0));
  truth(cv::Rect(20, 20, 40, 40)).setTo(255);  // 1600 true pixels
  cv::Mat predicted(100, 200, CV_8UC1, cv::Scalar(0));
  predicted(cv::Rect(20, 20, 40, 20)).setTo(255);  // half the truth: 800
  predicted(cv::Rect(60, 20, 3, 20)).setTo(255);   // a rim within 3 px of it: 60, not beyond
  predicted(cv::Rect(150, 70, 10, 10)).setTo(1);   // tissue far away: 100 (any non-zero value)
  const MaskScore s = score_mask(predicted, truth, 3);
  EXPECT_EQ(s.frames, 1u);
  EXPECT_EQ(s.pixels, 20000u);
  EXPECT_EQ(s.truth, 1600u);
  EXPECT_EQ(s.predicted, 960u);
  EXPECT_EQ(s.covered, 800u);
  EXPECT_EQ(s.beyond, 100u);
  EXPECT_DOUBLE_EQ(s.recall(), 0.5);
  EXPECT_DOUBLE_EQ(s.beyond_fraction(), 100.0 / 20000.0);
  // Without a margin the rim is beyond too.
  EXPECT_EQ(score_mask(predicted, truth, 0).beyond, 160u);
  // Summed over frames; a frame without a prediction or without truth.
  MaskScore total = s;
  total += score_mask(cv::Mat(), truth, 3);
  const MaskScore no_truth = score_mask(predicted, cv::Mat(100, 200, CV_8UC1, cv::Scalar(0)), 3);
  EXPECT_EQ(no_truth.beyond, 960u) << "without truth every prediction is beyond it";
  EXPECT_DOUBLE_EQ(no_truth.recall(), 0.0);
  total += no_truth;
  EXPECT_EQ(total.frames, 3u);
  EXPECT_EQ(total.truth, 3200u);
  EXPECT_EQ(total.covered, 800u);
  EXPECT_DOUBLE_EQ(total.recall(), 0.25);
  EXPECT_EQ(total.beyond, 1060u);
}

TEST(MaskScore, MismatchedMasksAreRefusedWithTheirSizes) {
  const cv::Mat truth(100, 200, CV_8UC1, cv::Scalar(0));
  try {
    score_mask(cv::Mat(50, 200, CV_8UC1, cv::Scalar(0)), truth, 3);
    ADD_FAILURE() << "a mask of another size was scored";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("200x50"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("200x100"), std::string::npos) << e.what();
  }
  EXPECT_THROW(score_mask(cv::Mat(), cv::Mat(), 3), InputError);
  EXPECT_THROW(score_mask(cv::Mat(), truth, -1), InputError);
}

}  // namespace
}  // namespace qdslam
