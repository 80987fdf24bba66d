// sparse_map_message: the keyframe path by timestamp, landmarks in id order with normals, and each
// landmark's colour from the first keyframe that observes it (its keypoint colour, else its colour
// image), grey when no coloured keyframe sees it; no colours at all without any.
#include "server/pipeline/map_message.hpp"

#include <gtest/gtest.h>

#include "core/map/map.hpp"

namespace qdslam::server {
namespace {

std::shared_ptr<FrameData> frame(double stamp, int keypoints) {
  auto f = std::make_shared<FrameData>();
  f->timestamp = stamp;
  f->width = 64;
  f->height = 48;
  for (int k = 0; k < keypoints; ++k) f->keypoints.emplace_back(cv::Point2f(10.0f + 10.0f * k, 20.0f), 7.0f);
  return f;
}

cv::Vec3b bgr(std::uint8_t b, std::uint8_t g, std::uint8_t r) {
  cv::Vec3b v;
  v[0] = b;
  v[1] = g;
  v[2] = r;
  return v;
}

SE3d at(double x) {
  SE3d T = SE3d::Identity();
  T.translation() = Eigen::Vector3d(x, 0, 0);
  return T;
}

TEST(SparseMapMessage, PathByTimeCloudByIdColoursFromTheFirstObservingKeyframe) {
  Map map;
  // Keyframe a (later timestamp, added first) keeps colours per keypoint; b has only a colour
  // image (as read from a map file); c has no colour.
  auto fa = frame(2.0, 2);
  fa->keypoint_colors.push_back(bgr(255, 0, 0));
  fa->keypoint_colors.push_back(bgr(0, 255, 0));
  auto fb = frame(1.0, 3);
  fb->color = cv::Mat(48, 64, CV_8UC3, cv::Scalar(0, 0, 200));
  auto fc = frame(3.0, 1);
  const KeyframeId a = map.add_keyframe(fa, at(0.0));
  const KeyframeId b = map.add_keyframe(fb, at(1.0));
  const KeyframeId c = map.add_keyframe(fc, at(2.0));
  const LandmarkId l0 = map.add_landmark({0, 0, 5}, a);
  const LandmarkId l1 = map.add_landmark({1, 0, 5}, a);
  const LandmarkId l2 = map.add_landmark({2, 0, 5}, b);
  const LandmarkId l3 = map.add_landmark({3, 0, 5}, c);
  map.add_observation(l0, a, 0);
  map.add_observation(l0, b, 0);  // a comes first: a's colour wins
  map.add_observation(l1, a, 1);
  map.add_observation(l2, b, 2);
  map.add_observation(l3, c, 0);  // only the colourless keyframe sees it

  const SparseMapMessage m = sparse_map_message(*map.snapshot());
  EXPECT_DOUBLE_EQ(m.stamp, 3.0);
  ASSERT_EQ(m.keyframes.size(), 3u);
  EXPECT_DOUBLE_EQ(m.keyframes[0].timestamp, 1.0);
  EXPECT_DOUBLE_EQ(m.keyframes[0].T_w_c.translation().x(), 1.0);
  EXPECT_DOUBLE_EQ(m.keyframes[2].timestamp, 3.0);
  ASSERT_TRUE(m.cloud);
  ASSERT_EQ(m.cloud->size(), 4u);
  ASSERT_EQ(m.cloud->colors.size(), 4u);
  ASSERT_EQ(m.cloud->normals.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(m.cloud->points[i].x(), static_cast<float>(i));
  EXPECT_EQ(m.cloud->colors[0], (Rgb{0, 0, 255}));  // a's first keypoint, BGR (255, 0, 0)
  EXPECT_EQ(m.cloud->colors[1], (Rgb{0, 255, 0}));
  EXPECT_EQ(m.cloud->colors[2], (Rgb{200, 0, 0}));      // b's colour image
  EXPECT_EQ(m.cloud->colors[3], (Rgb{128, 128, 128}));  // no coloured keyframe sees it
}

TEST(SparseMapMessage, NoColourAnywhereGivesACloudWithoutColours) {
  Map map;
  const KeyframeId a = map.add_keyframe(frame(1.0, 1), at(0.0));
  const LandmarkId l = map.add_landmark({0, 0, 5}, a);
  map.add_observation(l, a, 0);
  const SparseMapMessage m = sparse_map_message(*map.snapshot());
  ASSERT_EQ(m.cloud->size(), 1u);
  EXPECT_TRUE(m.cloud->colors.empty());
  EXPECT_EQ(m.cloud->normals.size(), 1u);
}

}  // namespace
}  // namespace qdslam::server
