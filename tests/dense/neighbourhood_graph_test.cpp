// The keyframe neighbourhood graph: edges obey the alpha range, each keyframe keeps at most
// max_neighbours, no duplicates, degenerate keyframes (NaN / inf poses, no depth) and zero
// baselines give no edge, with a reason; the snapshot version reads median depths from the map.
#include <gtest/gtest.h>

#include <limits>
#include <set>

#include "core/dense/neighbourhood_graph.hpp"
#include "dense/dense_test_scene.hpp"

namespace qdslam {
namespace {

const PinholeCamera kCam(test::test_intrinsics());

// Keyframes along x every `step` mm, 100 mm above the plane (median depth 100).
std::vector<GraphKeyframe> sweep(int n, double step) {
  std::vector<GraphKeyframe> k;
  for (int i = 0; i < n; ++i)
    k.push_back({static_cast<KeyframeId>(i), test::looking_down({step * i, 0.0, 100.0}), 100.0});
  return k;
}

TEST(NeighbourhoodGraph, EdgesObeyTheAlphaRangeAndStaySparse) {
  const auto kfs = sweep(40, 1.5);  // alpha 0.015 per step: 0.05..0.09 = 4..6 steps apart
  DensifyConfig c;
  const auto g = build_neighbourhood_graph(kfs, c, kCam);
  ASSERT_FALSE(g.edges.empty());
  std::set<std::pair<KeyframeId, KeyframeId>> seen;
  std::map<KeyframeId, int> degree;
  for (const auto& e : g.edges) {
    EXPECT_LT(e.first, e.second);
    EXPECT_TRUE(seen.insert({e.first, e.second}).second) << "duplicate edge";
    EXPECT_GE(e.alpha, c.alpha_min - 1e-12);
    EXPECT_LE(e.alpha, c.alpha_max + 1e-12);
    const int gap = static_cast<int>(e.second - e.first);
    EXPECT_GE(gap, 4);
    EXPECT_LE(gap, 6);
    ++degree[e.first];
    ++degree[e.second];
  }
  // O(#keyframes): each keyframe chose at most max_neighbours.
  EXPECT_LE(g.edges.size(), kfs.size() * static_cast<std::size_t>(c.max_neighbours));
  // The preferred neighbour is the one nearest the middle of the range (alpha 0.07: ~5 steps).
  c.max_neighbours = 1;
  const auto g1 = build_neighbourhood_graph(kfs, c, kCam);
  for (const auto& e : g1.edges) EXPECT_EQ(e.second - e.first, 5u);
  EXPECT_TRUE(g.rejected.empty());
}

// reference_spacing: of keyframes 0.3 mm apart (alpha 0.003), one in every ten joins with spacing
// 0.03; the others are left out with a reason naming the member they are near, and the graph
// over the members still obeys the alpha range. A keyframe turned away from its near members joins.
TEST(NeighbourhoodGraph, ReferenceSpacingLeavesOutKeyframesNearAnEarlierMember) {
  auto kfs = sweep(100, 0.3);
  DensifyConfig c;
  const auto all = build_neighbourhood_graph(kfs, c, kCam);
  c.reference_spacing = 0.03;
  const auto thin = build_neighbourhood_graph(kfs, c, kCam);
  std::set<KeyframeId> members;
  for (const auto& e : thin.edges) {
    members.insert(e.first);
    members.insert(e.second);
    EXPECT_GE(e.alpha, c.alpha_min - 1e-12);
    EXPECT_LE(e.alpha, c.alpha_max + 1e-12);
    EXPECT_EQ(e.first % 10, 0u) << "a keyframe within 3 mm of a member paired";
    EXPECT_EQ(e.second % 10, 0u);
  }
  EXPECT_GE(members.size(), 8u);
  EXPECT_LT(thin.edges.size() * 5, all.edges.size());
  ASSERT_EQ(thin.rejected.size(), 90u);
  EXPECT_NE(thin.rejected.front().reason.find("reference_spacing"), std::string::npos) << thin.rejected.front().reason;
  EXPECT_NE(thin.rejected.front().reason.find("keyframe 0"), std::string::npos) << thin.rejected.front().reason;
  // Keyframe 5 turned by 20 degrees: not the same view, so it joins.
  kfs[5].T_w_c = test::looking_down({1.5, 0.0, 100.0}, 20.0);
  const auto turned = build_neighbourhood_graph(kfs, c, kCam);
  EXPECT_EQ(turned.rejected.size(), 89u);
  for (const auto& r : turned.rejected) EXPECT_NE(r.keyframe, 5u);
}

TEST(NeighbourhoodGraph, PrefersSimilarViewingDirections) {
  std::vector<GraphKeyframe> kfs = {{0, test::looking_down({0, 0, 100}), 100.0},
                                    {1, test::looking_down({7, 0, 100}, 30.0), 100.0},
                                    {2, test::looking_down({-7, 0, 100}), 100.0}};
  DensifyConfig c;
  c.max_neighbours = 1;
  const auto g = build_neighbourhood_graph(kfs, c, kCam);
  bool zero_two = false;
  for (const auto& e : g.edges)
    if (e.first == 0 && e.second == 2) zero_two = true;
  EXPECT_TRUE(zero_two);
}

TEST(NeighbourhoodGraph, DegenerateKeyframesGetNoEdgeAndAReason) {
  auto kfs = sweep(12, 1.5);
  kfs[3].T_w_c.translation().x() = std::numeric_limits<double>::quiet_NaN();
  kfs[4].T_w_c.linear()(0, 0) = std::numeric_limits<double>::infinity();
  kfs[5].median_depth = 0.0;
  const auto g = build_neighbourhood_graph(kfs, DensifyConfig{}, kCam);
  for (const auto& e : g.edges) {
    for (KeyframeId bad : {3u, 4u, 5u}) {
      EXPECT_NE(e.first, bad);
      EXPECT_NE(e.second, bad);
    }
  }
  std::map<KeyframeId, std::string> why;
  for (const auto& r : g.rejected) why[r.keyframe] = r.reason;
  EXPECT_NE(why[3].find("non-finite"), std::string::npos);
  EXPECT_NE(why[4].find("non-finite"), std::string::npos);
  EXPECT_NE(why[5].find("median depth"), std::string::npos);
}

TEST(NeighbourhoodGraph, ZeroBaselineOrFarApartGivesNoEdge) {
  std::vector<GraphKeyframe> same = {{0, test::looking_down({0, 0, 100}), 100.0},
                                     {1, test::looking_down({0, 0, 100}), 100.0}};
  const auto g = build_neighbourhood_graph(same, DensifyConfig{}, kCam);
  EXPECT_TRUE(g.edges.empty());
  ASSERT_EQ(g.rejected.size(), 2u);
  EXPECT_NE(g.rejected[0].reason.find("baseline"), std::string::npos) << g.rejected[0].reason;
  std::vector<GraphKeyframe> far = {{0, test::looking_down({0, 0, 100}), 100.0},
                                    {1, test::looking_down({50, 0, 100}), 100.0}};
  EXPECT_TRUE(build_neighbourhood_graph(far, DensifyConfig{}, kCam).edges.empty());
  // In range but looking away from each other: no overlap.
  std::vector<GraphKeyframe> away = {{0, test::looking_down({0, 0, 100}), 100.0},
                                     {1, test::looking_down({7, 0, 100}, 60.0), 100.0}};
  EXPECT_TRUE(build_neighbourhood_graph(away, DensifyConfig{}, kCam).edges.empty());
}

TEST(NeighbourhoodGraph, SnapshotMedianDepthsComeFromTheMap) {
  const test::PlaneScene scene(test::test_intrinsics(), 60.0, 4.0);
  std::vector<SE3d> poses;
  for (int i = 0; i < 8; ++i) poses.push_back(test::looking_down({1.5 * i, 0.0, 80.0}));
  const auto map = test::plane_map(scene, poses);
  const auto snap = map->snapshot();
  const auto* kf = snap->keyframe(snap->keyframe_order.front());
  ASSERT_NE(kf, nullptr);
  const auto d = keyframe_median_depth(*snap, *kf);
  ASSERT_TRUE(d);
  EXPECT_NEAR(*d, 80.0, 1e-9);
  const auto g = build_neighbourhood_graph(*snap, DensifyConfig{}, PinholeCamera(scene.intrinsics()));
  // alpha = 1.5 k / 80: 0.05..0.09 means 3 or 4 steps apart.
  ASSERT_FALSE(g.edges.empty());
  for (const auto& e : g.edges) {
    EXPECT_GE(e.second - e.first, 3u);
    EXPECT_LE(e.second - e.first, 4u);
  }
}

}  // namespace
}  // namespace qdslam
