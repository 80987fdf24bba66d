// RefinedTrajectory: frames follow their reference keyframe's final pose, a frame that became a
// keyframe takes that keyframe's pose, culled keyframes follow a surviving neighbour (or keep their
// last known pose when none survives), older snapshots never overwrite newer poses, and the live
// trajectory stays as tracked.
#include "core/pipeline/refined_trajectory.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

namespace qdslam {
namespace {

SE3d pose(double x, double y, double yaw_deg) {
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, 0.5);
  return T;
}

// A snapshot of map `map_id` at `version` holding keyframes (id, frame index, T_w_c).
MapSnapshotPtr snapshot(std::uint64_t map_id, std::uint64_t version,
                        const std::vector<std::tuple<KeyframeId, std::size_t, SE3d>>& kfs) {
  auto s = std::make_shared<MapSnapshot>();
  s->map_id = map_id;
  s->version = version;
  for (const auto& [id, frame_index, T] : kfs) {
    auto f = std::make_shared<FrameData>();
    f->frame_index = frame_index;
    MapSnapshot::KeyframeView v;
    v.id = id;
    v.T_w_c = T;
    v.frame = f;
    s->keyframes.insert_or_assign(id, v);
    s->keyframe_order.push_back(id);
  }
  return s;
}

TrackingOutput tracked(std::size_t index, const MapSnapshotPtr& map, KeyframeId ref, const SE3d& T_w_c) {
  TrackingOutput o;
  o.frame_index = index;
  o.timestamp = 0.1 * static_cast<double>(index);
  o.map = map;
  o.T_w_c = T_w_c;
  o.reference = ref;
  o.T_c_ref = T_w_c.inverse() * map->keyframe(ref)->T_w_c;
  return o;
}

void expect_near(const SE3d& a, const SE3d& b) {
  EXPECT_TRUE(a.isApprox(b, 1e-9)) << "\n" << a.matrix() << "\nvs\n" << b.matrix();
}

TEST(RefinedTrajectory, FramesFollowTheirKeyframesFinalPoses) {
  const SE3d kf0 = pose(0, 0, 0), kf1 = pose(1, 0, 10);
  const auto s1 = snapshot(7, 1, {{0, 0, kf0}, {1, 4, kf1}});
  RefinedTrajectory t;
  const SE3d f5 = pose(1.2, 0.1, 12), f6 = pose(1.4, 0.1, 14);
  t.add(tracked(4, s1, 0, kf1));  // the frame that became keyframe 1 (tracked against keyframe 0)
  t.add(tracked(5, s1, 1, f5));
  t.add(tracked(6, s1, 1, f6));
  TrackingOutput lost;
  lost.frame_index = 7;
  lost.map = s1;
  t.add(lost);  // no pose: not part of the trajectory
  ASSERT_EQ(t.size(), 3u);

  // Bundle adjustment moves keyframe 1; keyframe 0 is culled (absent from the final map).
  const SE3d kf1_ba = pose(1.1, -0.05, 11);
  const auto final_map = snapshot(7, 5, {{1, 4, kf1_ba}});
  const Trajectory refined = t.compose(final_map);
  ASSERT_EQ(refined.size(), 3u);
  expect_near(refined[0].T_w_c, kf1_ba);  // frame 4 is keyframe 1
  expect_near(refined[1].T_w_c, kf1_ba * (kf1.inverse() * f5));
  expect_near(refined[2].T_w_c, kf1_ba * (kf1.inverse() * f6));
  EXPECT_DOUBLE_EQ(refined[2].timestamp, 0.6);
  // The live trajectory is what tracking published.
  ASSERT_EQ(t.live().size(), 3u);
  expect_near(t.live()[1].T_w_c, f5);
  EXPECT_FALSE(refined[1].T_w_c.isApprox(f5, 1e-6));  // the correction did change the frame
}

TEST(RefinedTrajectory, CulledKeyframesKeepTheirLastPoseAndOlderSnapshotsDoNotOverwrite) {
  const SE3d kf0 = pose(0, 0, 0), kf0_v2 = pose(0.05, 0, 1);
  RefinedTrajectory t;
  const SE3d f1 = pose(0.3, 0, 3);
  t.add(tracked(1, snapshot(3, 1, {{0, 0, kf0}}), 0, f1));
  t.observe(*snapshot(3, 2, {{0, 0, kf0_v2}}));  // refined once more, then culled
  t.observe(*snapshot(3, 1, {{0, 0, kf0}}));     // a stale copy arrives late: ignored
  const Trajectory refined = t.compose(snapshot(3, 9, {}));
  ASSERT_EQ(refined.size(), 1u);
  expect_near(refined[0].T_w_c, kf0_v2 * (kf0.inverse() * f1));
}

TEST(RefinedTrajectory, CulledKeyframesFollowTheirNearestSurvivingKeyframe) {
  // Keyframe 3 is culled; later a loop correction moves its neighbourhood (keyframe 4, the nearest
  // by id). Frames tracked against keyframe 3 move the same way instead of staying where it went.
  const SE3d kf0 = pose(0, 0, 0), kf3 = pose(1, 0, 5), kf4 = pose(2, 0.1, 8), kf9 = pose(5, 0, 0);
  RefinedTrajectory t;
  const SE3d f3 = pose(1.3, 0.05, 6);
  t.add(tracked(5, snapshot(4, 1, {{0, 0, kf0}, {3, 3, kf3}, {4, 4, kf4}, {9, 9, kf9}}), 3, f3));
  t.observe(*snapshot(4, 2, {{0, 0, kf0}, {4, 4, kf4}, {9, 9, kf9}}));  // keyframe 3 culled
  const SE3d correction = pose(0.4, -0.2, 7) * pose(0, 0, 0).inverse();
  const Trajectory refined = t.compose(snapshot(4, 3, {{0, 0, kf0}, {4, 4, correction * kf4}, {9, 9, kf9}}));
  ASSERT_EQ(refined.size(), 1u);
  expect_near(refined[0].T_w_c, correction * f3);
}

TEST(RefinedTrajectory, AnchorsOfCulledKeyframesChain) {
  const SE3d kf0 = pose(0, 0, 0), kf1 = pose(1, 0, 5), kf2 = pose(2, 0, 9);
  RefinedTrajectory t;
  const SE3d f3 = pose(0.2, 0.05, 1);
  t.add(tracked(3, snapshot(6, 1, {{0, 0, kf0}, {1, 1, kf1}, {2, 2, kf2}}), 0, f3));
  t.observe(*snapshot(6, 2, {{1, 1, kf1}, {2, 2, kf2}}));  // 0 goes, follows 1
  t.observe(*snapshot(6, 3, {{2, 2, kf2}}));               // 1 goes, follows 2
  const SE3d moved = pose(3, 1, 20);
  const Trajectory refined = t.compose(snapshot(6, 4, {{2, 2, moved}}));
  ASSERT_EQ(refined.size(), 1u);
  expect_near(refined[0].T_w_c, moved * kf2.inverse() * f3);
}

TEST(RefinedTrajectory, FramesOfAnotherMapAreLeftOutAndDoNotBorrowItsKeyframes) {
  const SE3d kf0 = pose(0, 0, 0);
  RefinedTrajectory t;
  const SE3d f1 = pose(0.2, 0, 2), f2 = pose(5.1, 5, 51);
  t.add(tracked(1, snapshot(1, 1, {{0, 0, kf0}}), 0, f1));
  // After a reset (or a new map of the atlas), map 2 reuses keyframe id 0 for another place.
  const auto map2 = snapshot(2, 1, {{0, 20, pose(5, 5, 50)}});
  t.add(tracked(21, map2, 0, f2));
  const Trajectory refined = t.compose(map2);
  ASSERT_EQ(refined.size(), 1u);  // map 1's frame is in another world
  EXPECT_DOUBLE_EQ(refined[0].timestamp, 2.1);
  expect_near(refined[0].T_w_c, f2);
  EXPECT_EQ(t.live(map2).size(), 1u);
  EXPECT_EQ(t.frame_indices(map2), std::vector<std::size_t>{21});
  // Without a final map every frame stays, map 1's at its own keyframe's pose.
  const Trajectory all = t.compose();
  ASSERT_EQ(all.size(), 2u);
  expect_near(all[0].T_w_c, f1);
}

// T with its translation in other units.
SE3d scaled(SE3d T, double s) {
  T.translation() *= s;
  return T;
}

TEST(RefinedTrajectory, FramesOfAMergedMapFollowTheirKeyframesNewIds) {
  // Map 1 (keyframes 0 and 1) is merged into map 2 at twice its scale; its keyframe 1 becomes
  // keyframe 7 there, and keyframe 0, culled before the merge (in a map-1 snapshot the trajectory
  // never saw), is not in the record. Map 2's later bundle adjustment moves keyframe 7.
  const SE3d a0 = pose(0, 0, 0), a1 = pose(1, 0, 10);
  RefinedTrajectory t;
  const SE3d f3 = pose(0.3, 0.1, 2), f4 = pose(1.2, 0.1, 12);
  t.add(tracked(3, snapshot(1, 1, {{0, 0, a0}, {1, 2, a1}}), 0, f3));
  t.add(tracked(4, snapshot(1, 1, {{0, 0, a0}, {1, 2, a1}}), 1, f4));
  constexpr double kScale = 2.0;
  auto records = std::make_shared<std::vector<MapMerge>>();
  records->push_back({1, {{1, 7}}, kScale});
  const SE3d moved = pose(10.2, -3.1, 41);
  auto final_map = snapshot(2, 6, {{0, 30, pose(9, 9, 0)}, {7, 2, moved}});
  std::const_pointer_cast<MapSnapshot>(final_map)->merges = records;
  const Trajectory refined = t.compose(final_map);
  ASSERT_EQ(refined.size(), 2u);
  expect_near(refined[0].T_w_c, moved * scaled(a1.inverse() * f3, kScale));
  expect_near(refined[1].T_w_c, moved * scaled(a1.inverse() * f4, kScale));
  EXPECT_EQ(t.frame_indices(final_map), (std::vector<std::size_t>{3, 4}));
  EXPECT_TRUE(t.live(final_map).empty()) << "their live poses are in map 1's world";
}

TEST(RefinedTrajectory, WithoutAReferenceTheTrackedPoseIsKept) {
  RefinedTrajectory t;
  TrackingOutput o;
  o.frame_index = 3;
  o.T_w_c = pose(1, 2, 3);
  t.add(o);
  const Trajectory refined = t.compose();
  ASSERT_EQ(refined.size(), 1u);
  expect_near(refined[0].T_w_c, pose(1, 2, 3));
}

}  // namespace
}  // namespace qdslam
