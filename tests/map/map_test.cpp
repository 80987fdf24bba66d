// Map store: observations both ways, covisibility, spanning tree, erasure, merging, snapshots.
#include <gtest/gtest.h>

#include <random>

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

// What a snapshot of `map` must hold, computed from the map's own accessors (not from its cache).
void expect_snapshot_matches(const Map& map, const MapSnapshot& s) {
  ASSERT_EQ(s.keyframes.size(), map.keyframe_count());
  ASSERT_EQ(s.landmarks.size(), map.landmark_count());
  std::vector<KeyframeId> order;
  for (const auto& [id, kf] : map.keyframes()) {
    order.push_back(id);
    const auto* v = s.keyframe(id);
    ASSERT_NE(v, nullptr) << "keyframe " << id;
    EXPECT_TRUE(v->T_w_c.isApprox(kf.T_w_c, 0.0)) << "keyframe " << id;
    EXPECT_EQ(v->landmarks, kf.landmarks) << "keyframe " << id;
    EXPECT_EQ(v->frame, kf.frame);
    std::vector<std::pair<KeyframeId, int>> covisible;
    for (KeyframeId o : map.covisible(id, MapSnapshot::KeyframeView::kViewCovisible))
      covisible.push_back({o, map.covisibility_weight(id, o)});
    EXPECT_EQ(v->covisible, covisible) << "keyframe " << id;
  }
  EXPECT_EQ(s.keyframe_order, order);
  for (const auto& [id, lm] : map.landmarks()) {
    const auto* v = s.landmark(id);
    ASSERT_NE(v, nullptr) << "landmark " << id;
    EXPECT_EQ(v->p_w, lm.p_w) << "landmark " << id;
    EXPECT_EQ(v->normal, lm.normal) << "landmark " << id;
    EXPECT_EQ(v->observations, static_cast<int>(lm.observations.size())) << "landmark " << id;
    std::vector<KeyframeId> observers;
    for (const auto& [kf, kp] : lm.observations) observers.push_back(kf);
    EXPECT_EQ(v->observers, observers) << "landmark " << id;
    EXPECT_EQ(v->min_distance, lm.min_distance);
    EXPECT_EQ(v->max_distance, lm.max_distance);
    ASSERT_EQ(v->descriptor.empty(), lm.descriptor.empty());
    if (!lm.descriptor.empty()) {
      EXPECT_EQ(cv::norm(v->descriptor, lm.descriptor, cv::NORM_HAMMING), 0.0);
    }
  }
}

// Snapshots are built from what changed since the previous one: after every kind of edit, in a
// random sequence with snapshots in between, the snapshot equals the map (and older snapshots
// still show the map as it was). Keyframes here have more neighbours than a view lists, so views
// whose strongest-neighbour list a change cannot reach are kept, and must still be right.
TEST(Map, IncrementalSnapshotsFollowEveryKindOfEdit) {
  Map map;
  std::mt19937 rng(5);
  auto pick = [&](std::size_t n) { return static_cast<std::size_t>(std::uniform_int_distribution<std::size_t>(0, n - 1)(rng)); };
  std::vector<KeyframeId> kfs;
  std::vector<LandmarkId> lms;
  std::vector<std::pair<MapSnapshotPtr, std::vector<Eigen::Vector3d>>> old;  // a snapshot and its landmark positions
  std::size_t longest = 0;  // the most neighbours a keyframe had
  for (int step = 0; step < 3000; ++step) {
    const int op = static_cast<int>(pick(10));
    if (kfs.size() < 3 || (op == 0 && pick(2) == 0)) {
      kfs.push_back(map.add_keyframe(frame_with(80, static_cast<unsigned char>(step)), at(0.1 * step)));
    } else if (op <= 2 || lms.size() < 5) {
      const LandmarkId l = map.add_landmark(Eigen::Vector3d(pick(100), pick(100), 10), kfs[pick(kfs.size())]);
      lms.push_back(l);
      for (int k = 0; k < 12; ++k) map.add_observation(l, kfs[pick(kfs.size())], static_cast<int>(pick(80)));
      map.update_landmark_appearance(l);
    } else if (op == 3) {
      map.add_observation(lms[pick(lms.size())], kfs[pick(kfs.size())], static_cast<int>(pick(80)));
    } else if (op == 4) {
      map.erase_observation(lms[pick(lms.size())], kfs[pick(kfs.size())]);
    } else if (op == 5) {
      map.update_covisibility(kfs[pick(kfs.size())]);
    } else if (op == 6) {
      if (Landmark* lm = map.landmark(lms[pick(lms.size())])) lm->p_w += Eigen::Vector3d(0.5, 0, 0);
      if (Keyframe* kf = map.keyframe(kfs[pick(kfs.size())])) kf->T_w_c.translation().y() += 0.25;
    } else if (op == 7) {
      map.merge_landmarks(lms[pick(lms.size())], lms[pick(lms.size())]);
    } else if (op == 8 && pick(20) == 0) {
      map.erase_keyframe(kfs[pick(kfs.size())]);
    } else if (op == 9 && pick(3) == 0) {
      map.erase_landmark(lms[pick(lms.size())]);
    } else {
      map.update_covisibility(kfs[pick(kfs.size())]);
    }
    if (pick(5) == 0) {
      const MapSnapshotPtr s = map.snapshot();
      expect_snapshot_matches(map, *s);
      for (const auto& [id, kf] : map.keyframes()) longest = std::max(longest, map.covisible(id).size());
      if (HasFailure()) return;
      std::vector<Eigen::Vector3d> positions;
      for (const auto& [id, v] : s->landmarks) positions.push_back(v.p_w);
      old.push_back({s, positions});
    }
  }
  EXPECT_GT(longest, MapSnapshot::KeyframeView::kViewCovisible) << "the bounded lists were not exercised";
  for (const auto& [s, positions] : old) {
    std::vector<Eigen::Vector3d> now;
    for (const auto& [id, v] : s->landmarks) now.push_back(v.p_w);
    EXPECT_EQ(now, positions) << "a snapshot changed after it was taken (version " << s->version << ")";
  }
}

// A snapshot rebuilds only what changed: moving one landmark costs one view, and every other view
// is the very object the previous snapshot holds.
TEST_F(Fixture, SnapshotSharesWhatDidNotChange) {
  const MapSnapshotPtr a = map.snapshot();
  const MapSnapshotPtr same = map.snapshot();
  EXPECT_EQ(map.last_snapshot_changes(), 0u);
  EXPECT_EQ(same->landmark(lms[0]), a->landmark(lms[0]));
  map.landmark(lms[2])->p_w = Eigen::Vector3d(7, 7, 7);
  const MapSnapshotPtr b = map.snapshot();
  EXPECT_EQ(map.last_snapshot_changes(), 1u);
  EXPECT_EQ(b->landmark(lms[2])->p_w, Eigen::Vector3d(7, 7, 7));
  EXPECT_EQ(a->landmark(lms[2])->p_w, Eigen::Vector3d(2, 0, 10));
  EXPECT_EQ(b->landmark(lms[3]), a->landmark(lms[3]));
  EXPECT_EQ(b->keyframe(k0), a->keyframe(k0));
  // A new observation changes the landmark and the keyframe, and covisibility the neighbours.
  map.add_observation(lms[0], k2, 0);
  map.update_covisibility(k2);
  const MapSnapshotPtr c = map.snapshot();
  EXPECT_NE(c->keyframe(k2), b->keyframe(k2));
  EXPECT_NE(c->landmark(lms[0]), b->landmark(lms[0]));
  EXPECT_EQ(c->landmark(lms[1]), b->landmark(lms[1]));
  expect_snapshot_matches(map, *c);
}

TEST(Map, DuplicateIdOnRestoreIsAnError) {
  Map m;
  m.restore_keyframe(4, frame_with(3), SE3d::Identity());
  EXPECT_THROW(m.restore_keyframe(4, frame_with(3), SE3d::Identity()), InputError);
  EXPECT_EQ(m.next_keyframe_id(), 5u);
}

}  // namespace
}  // namespace qdslam
