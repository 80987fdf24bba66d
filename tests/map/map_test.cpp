// Map store: observations both ways, covisibility, spanning tree, erasure, merging, snapshots.
#include <gtest/gtest.h>

#include "core/map/map.hpp"

namespace qdslam {
namespace {

FrameDataPtr frame_with(int n, unsigned char fill = 0) {
  auto f = std::make_shared<FrameData>();
  f->width = 640;
  f->height = 480;
  f->level_scales = {1.0, 1.2, 1.44};
  for (int i = 0; i < n; ++i) f->keypoints.emplace_back(cv::Point2f(10.0f * i, 5.0f), 31.0f, 0.0f, 1.0f, i % 3);
  f->descriptors = cv::Mat(n, 32, CV_8U, cv::Scalar(fill));
  for (int i = 0; i < n; ++i) f->descriptors.at<std::uint8_t>(i, 0) = static_cast<std::uint8_t>(i);
  f->normalized.assign(static_cast<size_t>(n), Eigen::Vector2d::Zero());
  return f;
}

SE3d at(double x) {
  SE3d T = SE3d::Identity();
  T.translation() = Eigen::Vector3d(x, 0, 0);
  return T;
}

// Three keyframes; landmarks 0..9 seen by kf0+kf1, 5..9 also by kf2.
struct Fixture : ::testing::Test {
  Map map;
  KeyframeId k0 = 0, k1 = 0, k2 = 0;
  std::vector<LandmarkId> lms;
  void SetUp() override {
    k0 = map.add_keyframe(frame_with(20), at(0));
    k1 = map.add_keyframe(frame_with(20), at(1));
    k2 = map.add_keyframe(frame_with(20), at(2));
    for (int i = 0; i < 10; ++i) {
      const LandmarkId l = map.add_landmark(Eigen::Vector3d(i, 0, 10), k0);
      map.add_observation(l, k0, i);
      map.add_observation(l, k1, i);
      if (i >= 5) map.add_observation(l, k2, i);
      lms.push_back(l);
    }
    for (KeyframeId k : {k0, k1, k2}) map.update_covisibility(k);
  }
};

TEST_F(Fixture, ObservationsAreLinkedBothWays) {
  EXPECT_EQ(map.keyframe(k1)->landmarks[3], lms[3]);
  EXPECT_EQ(map.landmark(lms[7])->observations.size(), 3u);
  EXPECT_EQ(map.keyframe(k2)->landmarks[3], kNoId);
}

TEST_F(Fixture, CovisibilityCountsSharedLandmarks) {
  EXPECT_EQ(map.covisibility_weight(k0, k1), 10);
  EXPECT_EQ(map.covisibility_weight(k1, k2), 5);
  EXPECT_EQ(map.covisibility_weight(k2, k0), 5);
  EXPECT_EQ(map.covisible(k1), (std::vector<KeyframeId>{k0, k2}));
  EXPECT_EQ(map.covisible(k1, 1), (std::vector<KeyframeId>{k0}));
  EXPECT_EQ(map.covisible(k1, 0, 6), (std::vector<KeyframeId>{k0}));
}

TEST_F(Fixture, SpanningTreeParentIsTheStrongestOlderKeyframe) {
  EXPECT_EQ(map.keyframe(k0)->parent, kNoId);
  EXPECT_EQ(map.keyframe(k1)->parent, k0);
  EXPECT_EQ(map.keyframe(k2)->parent, k0);  // tie 5/5 between k0 and k1: the lower id
}

TEST_F(Fixture, RelinkingAKeypointMovesTheObservation) {
  map.add_observation(lms[0], k1, 15);  // landmark 0 is now seen at keypoint 15 of k1
  EXPECT_EQ(map.keyframe(k1)->landmarks[0], kNoId);
  EXPECT_EQ(map.keyframe(k1)->landmarks[15], lms[0]);
  EXPECT_EQ(map.landmark(lms[0])->observations.at(k1), 15);
}

TEST_F(Fixture, ErasingAKeyframeReparentsAndDropsOrphans) {
  map.erase_keyframe(k0);
  EXPECT_EQ(map.keyframe(k0), nullptr);
  EXPECT_EQ(map.keyframe(k1)->parent, kNoId);
  EXPECT_EQ(map.keyframe(k2)->parent, k1);  // recomputed: k0 was its parent
  // Landmarks 0..4 were seen by k0 and k1 only: one observation left, so they are gone.
  for (int i = 0; i < 5; ++i) EXPECT_EQ(map.landmark(lms[static_cast<size_t>(i)]), nullptr);
  for (int i = 5; i < 10; ++i) EXPECT_EQ(map.landmark(lms[static_cast<size_t>(i)])->observations.size(), 2u);
  EXPECT_EQ(map.covisibility_weight(k1, k0), 0);
}

TEST_F(Fixture, MergeMovesObservationsAndErasesTheDuplicate) {
  // A duplicate of landmark 0 seen by k2 at keypoint 0.
  const LandmarkId dup = map.add_landmark(Eigen::Vector3d(0, 0, 10.1), k2);
  map.add_observation(dup, k2, 0);
  map.merge_landmarks(dup, lms[0]);
  EXPECT_EQ(map.landmark(dup), nullptr);
  EXPECT_EQ(map.landmark(lms[0])->observations.size(), 3u);
  EXPECT_EQ(map.keyframe(k2)->landmarks[0], lms[0]);
}

TEST_F(Fixture, AppearanceGivesDescriptorAndDistanceRange) {
  map.update_landmark_appearance(lms[6]);
  const Landmark* lm = map.landmark(lms[6]);
  ASSERT_FALSE(lm->descriptor.empty());
  EXPECT_EQ(lm->descriptor.at<std::uint8_t>(0, 0), 6);
  const double d = (lm->p_w - Eigen::Vector3d(0, 0, 0)).norm();
  // keypoint 6 is on level 0: max = d * 1, min = max / 1.44
  EXPECT_NEAR(lm->max_distance, d, 1e-9);
  EXPECT_NEAR(lm->min_distance, d / 1.44, 1e-9);
  const Eigen::Vector3d expected_normal = (Eigen::Vector3d(6, 0, 10).normalized() + Eigen::Vector3d(5, 0, 10).normalized() +
                                           Eigen::Vector3d(4, 0, 10).normalized()).normalized();
  EXPECT_LT((lm->normal - expected_normal).norm(), 1e-12);
}

TEST_F(Fixture, MedianDepth) {
  ASSERT_TRUE(map.median_depth(k0).has_value());
  EXPECT_DOUBLE_EQ(*map.median_depth(k0), 10.0);
}

TEST_F(Fixture, SnapshotIsAnIndependentCopy) {
  const MapSnapshotPtr s = map.snapshot();
  map.landmark(lms[2])->p_w = Eigen::Vector3d(99, 99, 99);
  map.erase_keyframe(k2);
  EXPECT_EQ(s->keyframes.size(), 3u);
  EXPECT_EQ(s->landmark(lms[2])->p_w, Eigen::Vector3d(2, 0, 10));
  EXPECT_EQ(s->keyframe(k1)->covisible.front().first, k0);
  EXPECT_EQ(s->keyframe_order, (std::vector<KeyframeId>{k0, k1, k2}));
  EXPECT_GT(map.snapshot()->version, s->version);
}

TEST(Map, DuplicateIdOnRestoreIsAnError) {
  Map m;
  m.restore_keyframe(4, frame_with(3), SE3d::Identity());
  EXPECT_THROW(m.restore_keyframe(4, frame_with(3), SE3d::Identity()), InputError);
  EXPECT_EQ(m.next_keyframe_id(), 5u);
}

}  // namespace
}  // namespace qdslam
