// Redundant keyframe culling: ORB-SLAM's criterion (landmarks seen by 3 other keyframes), never the
// first keyframe nor the new one.
#include <gtest/gtest.h>

#include "core/mapping/landmark_creation.hpp"

namespace qdslam {
namespace {

FrameDataPtr frame_with(int n) {
  auto f = std::make_shared<FrameData>();
  f->width = 640;
  f->height = 480;
  f->level_scales = {1.0, 1.2};
  for (int i = 0; i < n; ++i) f->keypoints.emplace_back(cv::Point2f(10.0f * i, 5.0f), 31.0f, 0.0f, 1.0f, 0);
  f->descriptors = cv::Mat(n, 32, CV_8U, cv::Scalar(0));
  f->normalized.assign(static_cast<size_t>(n), Eigen::Vector2d::Zero());
  return f;
}

// Six keyframes that all see the same 30 landmarks; the last is the new one.
struct SixViews {
  Map map;
  std::vector<KeyframeId> kfs;
  SixViews() {
    for (int k = 0; k < 6; ++k) {
      SE3d T = SE3d::Identity();
      T.translation().x() = 0.1 * k;
      kfs.push_back(map.add_keyframe(frame_with(30), T));
    }
    for (int i = 0; i < 30; ++i) {
      const LandmarkId l = map.add_landmark(Eigen::Vector3d(i, 0, 10), kfs[0]);
      for (KeyframeId k : kfs) map.add_observation(l, k, i);
    }
    for (KeyframeId k : kfs) map.update_covisibility(k);
  }
};

TEST(KeyframeCulling, RedundantNeighboursGoUntilLandmarksHaveThreeViewsLeft) {
  SixViews s;
  const MappingConfig config;
  // Keyframes 1, 2 and 3 go in turn (each leaves every landmark one view fewer); at 3 views left
  // a landmark no longer makes its keyframes redundant, so 4 stays, as do 0 (first) and 5 (new).
  EXPECT_EQ(cull_redundant_keyframes(s.map, s.kfs[5], config), 3);
  EXPECT_EQ(s.map.keyframe_count(), 3u);
  EXPECT_TRUE(s.map.keyframe(s.kfs[0]) && s.map.keyframe(s.kfs[4]) && s.map.keyframe(s.kfs[5]));
}

TEST(KeyframeCulling, RatioOneNeverCulls) {
  SixViews s;
  MappingConfig config;
  config.redundant_keyframe_ratio = 1.0;
  EXPECT_EQ(cull_redundant_keyframes(s.map, s.kfs[5], config), 0);
  EXPECT_EQ(s.map.keyframe_count(), 6u);
}

}  // namespace
}  // namespace qdslam
