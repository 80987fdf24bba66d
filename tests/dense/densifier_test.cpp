// The Densifier on a small map of a textured plane: batch and incremental give the same cloud,
// on the plane, with normals, colours and confidence; culled keyframes drop their points; a rigid
// move of the whole map moves the cloud without re-densifying, a changed relative pose
// re-densifies; set_matcher, reset and degenerate keyframes; the background thread runs at a lower
// priority in an arena of its own and calls the update hook.
#include "core/dense/densifier.hpp"

#include <gtest/gtest.h>
#include <Eigen/Geometry>
#include <sys/resource.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <limits>
#include <mutex>
#include <set>
#include <thread>

#include "core/dense/neighbourhood_graph.hpp"
#include "dense/dense_test_scene.hpp"
#include "plugins/ncc/ncc_matcher.hpp"
#include "sanitizers/bounds.hpp"

namespace qdslam {
namespace {

// Counts prepare() calls (= pairs densified with it).
class CountingMatcher final : public Matcher {
 public:
  std::unique_ptr<PairMatcher> prepare(const cv::Mat& a, const cv::Mat& va, const cv::Mat& b,
                                       const cv::Mat& vb) const override {
    ++calls;
    return inner_.prepare(a, va, b, vb);
  }
  mutable std::atomic<int> calls{0};

 private:
  NccMatcher inner_{NccOptions{}};
};

// The snapshot with only the keyframes `ids`, in that order (same map id).
MapSnapshotPtr only_keyframes(const MapSnapshot& full, const std::vector<KeyframeId>& ids) {
  auto s = std::make_shared<MapSnapshot>(full);
  s->keyframe_order = ids;
  for (auto it = s->keyframes.begin(); it != s->keyframes.end();)
    it = std::find(ids.begin(), ids.end(), it->first) != ids.end() ? std::next(it) : s->keyframes.erase(it);
  return s;
}

// The snapshot with only the first n keyframes (same map id).
MapSnapshotPtr first_keyframes(const MapSnapshot& full, std::size_t n) {
  return only_keyframes(full, {full.keyframe_order.begin(), full.keyframe_order.begin() + static_cast<std::ptrdiff_t>(n)});
}

struct Scene {
  test::PlaneScene plane{test::test_intrinsics(), 80.0, 4.0, 1.5};
  PinholeCamera cam{plane.intrinsics()};
  std::shared_ptr<Map> map;
  MapSnapshotPtr full;
  Scene() {
    std::vector<SE3d> poses;
    for (int i = 0; i < 7; ++i) poses.push_back(test::looking_down({1.5 * i, 0.3 * i, 80.0}, 5.0));
    map = test::plane_map(plane, poses);
    full = map->snapshot();
  }
  MapSnapshotPtr first(std::size_t n) const { return first_keyframes(*full, n); }
};

double plane_rmse(const PointCloud& c, const SE3d& T = SE3d::Identity()) {
  double sq = 0;
  for (const auto& p : c.points) {
    const double d = (T.inverse() * p.cast<double>()).z();
    sq += d * d;
  }
  return std::sqrt(sq / std::max<std::size_t>(1, c.size()));
}

TEST(Densifier, BatchCloudLiesOnThePlane) {
  const Scene s;
  const NccMatcher m(NccOptions{});
  DensifyStats st;
  const PointCloud c = densify_map_batch(*s.full, s.cam, DensifyConfig{}, m, &st);
  const auto g = build_neighbourhood_graph(*s.full, DensifyConfig{}, s.cam);
  EXPECT_EQ(st.pairs_done, g.edges.size());
  EXPECT_EQ(st.pairs_pending, 0u);
  EXPECT_GT(st.propagated, 50000u);
  EXPECT_EQ(st.points, c.size());
  ASSERT_GT(c.size(), 20000u);
  EXPECT_LT(plane_rmse(c), 0.3);
  ASSERT_EQ(c.normals.size(), c.size());
  ASSERT_EQ(c.colors.size(), c.size());
  ASSERT_NE(c.scalar("confidence"), nullptr);
  std::size_t up = 0;
  for (const auto& n : c.normals) up += n.z() > 0.9f;
  EXPECT_GT(up, c.size() * 9 / 10);
}

// image_scale 0.5: the pairs run on the keyframes resized to half width and height (camera,
// masks and keypoints with them): the cloud still lies on the plane, the voxels are twice as
// large, so about a quarter of the points.
TEST(Densifier, HalfImageScaleCloudLiesOnThePlaneWithAQuarterOfThePoints) {
  const Scene s;
  const NccMatcher m(NccOptions{});
  const PointCloud full = densify_map_batch(*s.full, s.cam, DensifyConfig{}, m);
  DensifyConfig half;
  half.image_scale = 0.5;
  DensifyStats st;
  const PointCloud c = densify_map_batch(*s.full, s.cam, half, m, &st);
  EXPECT_EQ(st.pairs_failed, 0u) << st.last_reason;
  ASSERT_GT(full.size(), 20000u);
  EXPECT_LT(plane_rmse(c), 0.3);
  EXPECT_GT(c.size(), full.size() / 8);
  EXPECT_LT(c.size(), full.size() / 2);
  // The points span the same part of the plane as at full size, less a border: the 19 px window
  // reaches twice as far in the resized images.
  auto extent = [](const PointCloud& pc) {
    Eigen::AlignedBox3f box;
    for (const auto& p : pc.points) box.extend(p);
    return box;
  };
  const Eigen::AlignedBox3f a = extent(full), b = extent(c);
  EXPECT_TRUE(Eigen::AlignedBox3f(a.min() - Eigen::Vector3f::Constant(1.0f), a.max() + Eigen::Vector3f::Constant(1.0f))
                  .contains(b));
  EXPECT_GT(b.sizes().x(), 0.8f * a.sizes().x());
  EXPECT_GT(b.sizes().y(), 0.8f * a.sizes().y());
  DensifyConfig bad;
  bad.image_scale = 0.0;
  EXPECT_THROW(Densifier(bad, s.cam, std::make_shared<NccMatcher>(NccOptions{})), ConfigError);
}

// match_level 1: pairs match on the half-size level and refine at full size, the depth maps and
// fusion are on the level, the voxels keep the full size's footprint: the cloud lies on the plane
// as closely as at full size, with the same extent.
TEST(Densifier, CoarseToFineCloudLiesOnThePlaneAsAtFullSize) {
  const Scene s;
  const NccMatcher m(NccOptions{});
  DensifyStats full_stats;
  const PointCloud full = densify_map_batch(*s.full, s.cam, DensifyConfig{}, m, &full_stats);
  DensifyConfig coarse;
  coarse.match_level = 1;
  coarse.window = 9;
  const NccMatcher m9(NccOptions{9});
  DensifyStats st;
  const PointCloud c = densify_map_batch(*s.full, s.cam, coarse, m9, &st);
  EXPECT_EQ(st.pairs_failed, 0u) << st.last_reason;
  EXPECT_EQ(st.pairs_done, full_stats.pairs_done);
  EXPECT_LT(st.propagated, full_stats.propagated / 2);
  ASSERT_GT(c.size(), full.size() / 4);
  EXPECT_LT(plane_rmse(c), 1.1 * plane_rmse(full) + 0.02) << "full size " << plane_rmse(full);
  Eigen::AlignedBox3f a, b;
  for (const auto& p : full.points) a.extend(p);
  for (const auto& p : c.points) b.extend(p);
  EXPECT_GT(b.sizes().x(), 0.9f * a.sizes().x());
  EXPECT_GT(b.sizes().y(), 0.9f * a.sizes().y());
  // The held-out check reads the level's depth maps with the level's camera.
  Densifier d(coarse, s.cam, std::make_shared<NccMatcher>(NccOptions{9}));
  d.add_snapshot(s.full);
  const PointCloud fc = d.finish();
  const HeldOutReport q = d.held_out_check(fc);
  EXPECT_GT(q.compared, 1000u);
  EXPECT_GT(q.agreeing_fraction, 0.5);
}

// A textureless disc (radius 5 mm, ~19 px) in the textured plane: without hole filling nothing
// there is interpolated; with it (the default) the disc is filled on the plane, and those points
// are marked interpolated.
TEST(Densifier, FillsATexturelessDiscOnThePlaneAndMarksIt) {
  const test::PlaneScene plane(test::test_intrinsics(), 80.0, 4.0, 1.5, false, 7, 5.0);
  const PinholeCamera cam(plane.intrinsics());
  std::vector<SE3d> poses;
  for (int i = 0; i < 7; ++i) poses.push_back(test::looking_down({1.5 * i - 4.5, 0.3 * i - 0.9, 80.0}, 5.0));
  const MapSnapshotPtr map = test::plane_map(plane, poses)->snapshot();
  auto m = std::make_shared<NccMatcher>(NccOptions{});
  auto in_disc = [](const Eigen::Vector3f& p) { return std::hypot(p.x(), p.y()) < 3.0f; };
  auto interpolated_in_disc = [&](const PointCloud& c) {
    const ScalarField* f = c.scalar("interpolated");
    std::size_t n = 0;
    for (std::size_t i = 0; f && i < c.size(); ++i) {
      if (f->values[i] != 1.0f) continue;
      EXPECT_LT(std::hypot(c.points[i].x(), c.points[i].y()), 6.0f) << "interpolated outside the disc";
      EXPECT_LT(std::abs(c.points[i].z()), 0.05f) << "on the plane z = 0";
      n += in_disc(c.points[i]);
    }
    return n;
  };
  DensifyConfig off;
  off.fill_holes = false;
  EXPECT_EQ(interpolated_in_disc(densify_map_batch(*map, cam, off, *m)), 0u);
  // The inner 3 mm disc is ~28 mm^2, at one interpolated point per 4x4 px (~1.1 mm^2 at 80 mm):
  // a few dozen where nothing was measured.
  EXPECT_GT(interpolated_in_disc(densify_map_batch(*map, cam, DensifyConfig{}, *m)), 30u);  // 68 here
}

TEST(Densifier, IncrementalEqualsBatch) {
  const Scene s;
  auto m = std::make_shared<NccMatcher>(NccOptions{});
  const PointCloud batch = densify_map_batch(*s.full, s.cam, DensifyConfig{}, *m);
  Densifier d(DensifyConfig{}, s.cam, m);
  for (std::size_t n = 1; n <= s.full->keyframe_order.size(); ++n) d.add_snapshot(s.first(n));
  for (int i = 0; i < kSettleSnapshots; ++i) d.add_snapshot(s.full);
  const PointCloud inc = d.finish();
  ASSERT_EQ(inc.size(), batch.size());
  for (std::size_t i = 0; i < inc.size(); i += 97) EXPECT_LT((inc.points[i] - batch.points[i]).norm(), 1e-3);
  const DensifyStats st = d.stats();
  EXPECT_EQ(st.pairs_pending, 0u);
  EXPECT_EQ(st.pairs_done, d.graph_edges());
  EXPECT_EQ(d.cloud().size(), inc.size());
  // The fused keyframes' noise scales were measured (the rendered plane's depths disagree by
  // more than the bare geometric prediction, never by nothing) and reported.
  EXPECT_GT(st.noise_scale_median, 0.0);
  EXPECT_NE(st.noise_scale_median, 1.0);
  EXPECT_GE(st.noise_scale_max, st.noise_scale_median);
}

// A sweep that starts far from the surface and comes closer: the grid sized with the first
// keyframes' depth is rebuilt once the median over all keyframes moved by more than 10 %, so the
// incremental cloud ends with (about) the batch cloud's voxel size and point count.
TEST(Densifier, IncrementalGridFollowsTheMedianDepth) {
  const test::PlaneScene plane{test::test_intrinsics(), 80.0, 4.0, 1.5};
  const PinholeCamera cam{plane.intrinsics()};
  std::vector<SE3d> poses;
  for (int i = 0; i < 7; ++i) poses.push_back(test::looking_down({1.5 * i, 0.3 * i, 100.0 - 6.0 * i}, 5.0));
  const auto map = test::plane_map(plane, poses);
  const MapSnapshotPtr full = map->snapshot();
  std::vector<double> depths;
  for (KeyframeId id : full->keyframe_order) depths.push_back(*keyframe_median_depth(*full, full->keyframes.at(id)));
  std::sort(depths.begin(), depths.end());
  const double expected = DensifyConfig{}.voxel_footprints * depths[depths.size() / 2] / cam.intrinsics().fx;

  auto m = std::make_shared<NccMatcher>(NccOptions{});
  const PointCloud batch = densify_map_batch(*full, cam, DensifyConfig{}, *m);
  Densifier d(DensifyConfig{}, cam, m);
  // The first three keyframes fused (finish() mid-sweep fuses what there is), then the rest.
  for (std::size_t n = 1; n <= 3; ++n) d.add_snapshot(first_keyframes(*full, n));
  d.finish();
  const double first_size = d.voxel_size();
  for (std::size_t n = 4; n <= full->keyframe_order.size(); ++n) d.add_snapshot(first_keyframes(*full, n));
  for (int i = 0; i < kSettleSnapshots; ++i) d.add_snapshot(full);
  const PointCloud inc = d.finish();
  ASSERT_GT(first_size, 0.0);
  EXPECT_GT(first_size, 1.1 * expected) << "the first keyframes are farther away than the median";
  EXPECT_NEAR(d.voxel_size(), expected, 0.1 * expected);
  ASSERT_GT(batch.size(), 2000u);
  EXPECT_NEAR(static_cast<double>(inc.size()), static_cast<double>(batch.size()), 0.25 * static_cast<double>(batch.size()));
}

TEST(Densifier, CulledKeyframeDropsItsPairs) {
  const Scene s;
  auto m = std::make_shared<NccMatcher>(NccOptions{});
  Densifier d(DensifyConfig{}, s.cam, m);
  d.add_snapshot(s.full);
  const PointCloud all = d.finish();
  // Cull the first keyframe: its pairs (it is their reference) disappear.
  auto culled = std::make_shared<MapSnapshot>(*s.full);
  const KeyframeId gone = culled->keyframe_order.front();
  culled->keyframes.erase(gone);
  culled->keyframe_order.erase(culled->keyframe_order.begin());
  culled->version += 1;
  d.add_snapshot(culled);
  const PointCloud after = d.finish();
  EXPECT_LT(after.size(), all.size());
  // Pairs with the culled keyframe are gone; the pairs left are those of the new graph, as in a
  // batch run over the culled map.
  const auto after_graph = build_neighbourhood_graph(*culled, DensifyConfig{}, s.cam);
  EXPECT_EQ(d.stats().pairs_done, after_graph.edges.size());
  const PointCloud batch = densify_map_batch(*culled, s.cam, DensifyConfig{}, *m);
  EXPECT_NEAR(static_cast<double>(after.size()), static_cast<double>(batch.size()), 0.01 * batch.size());
  // Culling everything but two keyframes that never paired leaves nothing.
  d.add_snapshot(only_keyframes(*culled, {culled->keyframe_order.front(), culled->keyframe_order.back()}));
  EXPECT_TRUE(d.finish().empty());
  EXPECT_EQ(d.stats().pairs_done, 0u);
}

TEST(Densifier, RigidMoveFollowsAndRelativeChangeRedensifies) {
  const Scene s;
  auto counting = std::make_shared<CountingMatcher>();
  Densifier d(DensifyConfig{}, s.cam, counting);
  d.add_snapshot(s.full);
  const PointCloud before = d.finish();
  const int densified = counting->calls;
  ASSERT_GT(densified, 0);

  // Loop closure moving the whole map rigidly: no pair is densified again; the cloud moves.
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(5.0, -2.0, 3.0);
  auto moved = std::make_shared<MapSnapshot>(*s.full);
  moved->keyframes.modify_all([&](MapSnapshot::KeyframeView& kf) { kf.T_w_c = T * kf.T_w_c; });
  moved->landmarks.modify_all([&](MapSnapshot::LandmarkView& lm) { lm.p_w = T * lm.p_w; });
  d.add_snapshot(moved);
  const PointCloud after = d.finish();
  EXPECT_EQ(counting->calls, densified);
  EXPECT_EQ(d.stats().pairs_redone, 0u);
  EXPECT_LT(plane_rmse(after, T), 0.3);
  // The same points moved: as many as densifying the moved map from scratch gives (the voxel
  // grid does not move with the map, so the count before the move differs).
  const NccMatcher ncc(NccOptions{});
  const PointCloud fresh = densify_map_batch(*moved, s.cam, DensifyConfig{}, ncc);
  EXPECT_NEAR(static_cast<double>(after.size()), static_cast<double>(fresh.size()), 0.01 * fresh.size());
  EXPECT_FALSE(before.empty());

  // One keyframe turns by 0.03 deg relative to the others (local BA's nudge: between the
  // re-triangulation and the re-densification bounds): its pairs keep their matches and are
  // triangulated again, nothing is matched again.
  static_assert(kRetriangulateAngleDeg < 0.03 && 0.03 < kRedensifyAngleDeg);
  auto nudged = std::make_shared<MapSnapshot>(*moved);
  const KeyframeId last = nudged->keyframe_order.back();
  nudged->keyframes.modify(last, [](MapSnapshot::KeyframeView& kf) {
    kf.T_w_c.linear() = kf.T_w_c.linear() * Eigen::AngleAxisd(0.03 * M_PI / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix();
  });
  d.add_snapshot(nudged);
  const PointCloud after_nudge = d.finish();
  EXPECT_EQ(counting->calls, densified);
  EXPECT_EQ(d.stats().pairs_redone, 0u);
  EXPECT_GT(d.stats().pairs_retriangulated, 0u);
  EXPECT_NEAR(static_cast<double>(after_nudge.size()), static_cast<double>(after.size()), 0.02 * after.size());

  // One keyframe moves relative to the others: its pairs are densified again.
  auto bent = std::make_shared<MapSnapshot>(*moved);
  bent->keyframes.modify(last, [](MapSnapshot::KeyframeView& kf) { kf.T_w_c.translation() += Eigen::Vector3d(0.5, 0.0, 0.0); });
  d.add_snapshot(bent);
  d.finish();
  EXPECT_GT(counting->calls, densified);
  EXPECT_GT(d.stats().pairs_redone, 0u);
}

// A keyframe that moves so far that its baseline ratio to every partner leaves [alpha_min,
// alpha_max] takes its pairs out of the graph: their results go with them (before 2026-12-22
// they stayed in the reference keyframes' fusion), and the cloud is that of a batch run.
TEST(Densifier, PairThatLeavesTheGraphIsDropped) {
  const Scene s;
  auto m = std::make_shared<NccMatcher>(NccOptions{});
  Densifier d(DensifyConfig{}, s.cam, m);
  d.add_snapshot(s.full);
  d.finish();
  const std::size_t before = d.stats().pairs_done;
  auto far = std::make_shared<MapSnapshot>(*s.full);
  const KeyframeId last = far->keyframe_order.back();
  far->keyframes.modify(last, [](MapSnapshot::KeyframeView& kf) { kf.T_w_c.translation() += Eigen::Vector3d(12.0, 0.0, 0.0); });
  far->version += 1;
  const auto graph = build_neighbourhood_graph(*far, DensifyConfig{}, s.cam);
  for (const auto& e : graph.edges) ASSERT_TRUE(e.first != last && e.second != last) << "the move must end its pairs";
  ASSERT_LT(graph.edges.size(), before);
  d.add_snapshot(far);
  const PointCloud after = d.finish();
  EXPECT_EQ(d.stats().pairs_done, graph.edges.size());
  const PointCloud batch = densify_map_batch(*far, s.cam, DensifyConfig{}, *m);
  ASSERT_FALSE(batch.empty());
  EXPECT_NEAR(static_cast<double>(after.size()), static_cast<double>(batch.size()), 0.01 * batch.size());
  EXPECT_LT(plane_rmse(after), 0.3);
}

// A pair whose keyframes no other depth map can confirm (a component of the graph of its own) is
// fused unchecked only when it is the whole map (the first pair of a run, a two-keyframe map):
// beside other keyframes an isolated pair is where wrong depths survived.
TEST(Densifier, IsolatedPairIsFusedOnlyWhenItIsTheWholeMap) {
  const test::PlaneScene plane{test::test_intrinsics(), 80.0, 4.0, 1.5};
  const PinholeCamera cam{plane.intrinsics()};
  std::vector<SE3d> poses;
  for (int i = 0; i < 7; ++i) poses.push_back(test::looking_down({1.5 * i, 0.3 * i, 80.0}, 5.0));
  poses.push_back(test::looking_down({30.0, 0.0, 80.0}, 5.0));  // 5 mm apart: alpha 0.0625,
  poses.push_back(test::looking_down({35.0, 0.0, 80.0}, 5.0));  // >= 21 mm from the others
  const auto map = test::plane_map(plane, poses);
  const MapSnapshotPtr full = map->snapshot();
  const KeyframeId far_a = full->keyframe_order[7], far_b = full->keyframe_order[8];
  const auto graph = build_neighbourhood_graph(*full, DensifyConfig{}, cam);
  bool far_pair = false;
  for (const auto& e : graph.edges) {
    if (e.first == far_a && e.second == far_b) far_pair = true;
    else ASSERT_TRUE(e.first != far_a && e.first != far_b && e.second != far_a && e.second != far_b);
  }
  ASSERT_TRUE(far_pair) << "the two far keyframes must pair only with each other";
  // World x beyond 55 mm is seen by the far pair alone (the others see up to x ~ 51).
  const auto beyond = [](const PointCloud& c) {
    return std::count_if(c.points.begin(), c.points.end(), [](const Eigen::Vector3f& p) { return p.x() > 55.0f; });
  };
  const NccMatcher ncc(NccOptions{});
  const PointCloud all = densify_map_batch(*full, cam, DensifyConfig{}, ncc);
  EXPECT_GT(all.size(), 5000u);
  EXPECT_EQ(beyond(all), 0);
  const PointCloud alone = densify_map_batch(*only_keyframes(*full, {far_a, far_b}), cam, DensifyConfig{}, ncc);
  EXPECT_GT(beyond(alone), 1000);
  EXPECT_LT(plane_rmse(alone), 0.3);
}

// Keyframes that held still for kSpeculateSnapshots snapshots but not kSettleSnapshots: nothing
// is settled, yet the idle background densifies their pairs on speculation, so that finish() has
// none left to do when they do not move afterwards.
TEST(Densifier, IdleBackgroundSpeculatesAndFinishHasNothingLeft) {
  static_assert(kSpeculateSnapshots < kSettleSnapshots);
  const Scene s;
  Densifier d(DensifyConfig{}, s.cam, std::make_shared<NccMatcher>(NccOptions{}));
  for (int i = 0; i < kSpeculateSnapshots; ++i) d.add_snapshot(s.full);
  const std::size_t edges = d.graph_edges();
  // Two or more: the one background thread adds a pair's time after storing it, so when all are
  // stored the earlier pairs' times are in.
  ASSERT_GE(edges, 2u);
  const auto deadline = std::chrono::steady_clock::now() + test::bound(std::chrono::seconds(60));
  while (d.stats().pairs_done < edges && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const DensifyStats before = d.stats();
  ASSERT_EQ(before.pairs_done, edges) << "the background did not speculate on every pair";
  EXPECT_EQ(before.pairs_speculative, edges);
  EXPECT_EQ(before.pairs_redone, 0u);
  EXPECT_GT(before.background_pair_ms, 0.0);
  EXPECT_FALSE(d.finish().empty());
  EXPECT_EQ(d.stats().finish_pairs, 0u);
}

TEST(Densifier, SetMatcherAppliesToLaterPairs) {
  const Scene s;
  auto a = std::make_shared<CountingMatcher>(), b = std::make_shared<CountingMatcher>();
  Densifier d(DensifyConfig{}, s.cam, a);
  d.add_snapshot(s.first(5));
  d.finish();
  const int first = a->calls;
  EXPECT_GT(first, 0);
  d.set_matcher(b);
  d.add_snapshot(s.full);
  d.finish();
  EXPECT_EQ(a->calls, first);
  EXPECT_GT(b->calls, 0);
  EXPECT_THROW(d.set_matcher(nullptr), InputError);
}

TEST(Densifier, ResetAndNewMapForgetEverything) {
  const Scene s;
  Densifier d(DensifyConfig{}, s.cam, std::make_shared<NccMatcher>(NccOptions{}));
  d.add_snapshot(s.full);
  ASSERT_FALSE(d.finish().empty());
  d.reset();
  EXPECT_TRUE(d.cloud().empty());
  EXPECT_EQ(d.stats().pairs_done, 0u);
  EXPECT_TRUE(d.finish().empty());
  // A snapshot of another map replaces the old one's results.
  d.add_snapshot(s.full);
  const std::size_t n = d.finish().size();
  auto other = std::make_shared<MapSnapshot>(*s.full);
  other->map_id += 1000;
  other->keyframe_order.resize(2);
  d.add_snapshot(other);
  EXPECT_LT(d.finish().size(), n);
}

// The keyframes `ids` of `from` added to `to` under the ids id + `offset`, in a world scaled by
// `scale` about its origin (the plane z = 0 stays where it is), as a merge into a map of another
// scale carries them; `from`'s landmarks are all copied, scaled the same way.
void add_scaled(MapSnapshot& to, const MapSnapshot& from, const std::vector<KeyframeId>& ids, KeyframeId offset,
                double scale) {
  for (KeyframeId id : ids) {
    MapSnapshot::KeyframeView kf = from.keyframes.at(id);
    kf.id = id + offset;
    kf.T_w_c.translation() *= scale;
    to.keyframes.insert_or_assign(kf.id, kf);
    to.keyframe_order.push_back(kf.id);
  }
  std::sort(to.keyframe_order.begin(), to.keyframe_order.end());
  for (const auto& [id, lm] : from.landmarks) {
    MapSnapshot::LandmarkView v = lm;
    v.p_w *= scale;
    to.landmarks.insert_or_assign(id, v);
  }
}

// The atlas: back in an earlier map, its pairs come back from the shelf instead of being
// densified again; reset() empties the shelf.
TEST(Densifier, BackInAnEarlierMapItsPairsAreKept) {
  const Scene s;
  auto counting = std::make_shared<CountingMatcher>();
  Densifier d(DensifyConfig{}, s.cam, counting);
  d.add_snapshot(s.full);
  const std::size_t n = d.finish().size();
  const int first = counting->calls;
  ASSERT_GT(n, 0u);
  ASSERT_GT(first, 0);
  auto other = std::make_shared<MapSnapshot>(*s.first(4));
  other->map_id += 1000;
  d.add_snapshot(other);
  const std::size_t m = d.finish().size();
  EXPECT_GT(m, 0u);
  EXPECT_LT(m, n);
  const int second = counting->calls;
  EXPECT_GT(second, first);
  d.add_snapshot(s.full);
  const PointCloud back = d.finish();
  EXPECT_EQ(counting->calls, second) << "pairs of the earlier map were densified again";
  EXPECT_EQ(back.size(), n);
  EXPECT_LT(plane_rmse(back), 0.3);
  // And the other map's pairs went to the shelf in turn.
  d.add_snapshot(other);
  EXPECT_EQ(d.finish().size(), m);
  EXPECT_EQ(counting->calls, second);
  d.reset();
  d.add_snapshot(s.full);
  EXPECT_EQ(d.finish().size(), n);
  EXPECT_EQ(counting->calls, second + first) << "reset() kept shelved pairs";
}

// The atlas merged map A into map B, whose scale is twice A's: A's keyframes are in B under new
// ids. Their pairs are taken over from the shelf at B's scale: only pairs with B's own keyframes
// are densified, and the cloud lies on the plane as a cloud densified from scratch does.
TEST(Densifier, MergedMapBringsItsPairsAtTheMergedScale) {
  const Scene s;
  constexpr double kScale = 2.0;
  constexpr KeyframeId kOwn = 100, kMerged = 200;
  const std::vector<KeyframeId> all(s.full->keyframe_order.begin(), s.full->keyframe_order.end());
  const std::vector<KeyframeId> last(all.end() - 4, all.end());
  auto b = std::make_shared<MapSnapshot>();
  b->map_id = s.full->map_id + 1000;
  add_scaled(*b, *s.full, last, kOwn, kScale);
  auto merged = std::make_shared<MapSnapshot>(*b);
  merged->version = b->version + 1;
  add_scaled(*merged, *s.full, all, kMerged, kScale);
  MapMerge merge;
  merge.from_map = s.full->map_id;
  merge.scale = kScale;
  for (KeyframeId id : all) merge.keyframes.emplace_back(id, id + kMerged);
  merged->merges = std::make_shared<const std::vector<MapMerge>>(std::vector<MapMerge>{merge});

  auto counting = std::make_shared<CountingMatcher>();
  Densifier d(DensifyConfig{}, s.cam, counting);
  d.add_snapshot(s.full);
  ASSERT_FALSE(d.finish().empty());
  const std::size_t a_edges = d.graph_edges();
  d.add_snapshot(b);
  ASSERT_FALSE(d.finish().empty());
  const int before = counting->calls;
  d.add_snapshot(merged);
  const PointCloud carried = d.finish();
  const int densified = counting->calls - before;
  ASSERT_GT(d.graph_edges(), a_edges);
  EXPECT_LE(densified, static_cast<int>(d.graph_edges() - a_edges)) << "the merged map's pairs were densified again";

  auto fresh_matcher = std::make_shared<CountingMatcher>();
  Densifier fresh(DensifyConfig{}, s.cam, fresh_matcher);
  fresh.add_snapshot(merged);
  const PointCloud scratch = fresh.finish();
  EXPECT_EQ(fresh_matcher->calls, static_cast<int>(fresh.graph_edges()));
  ASSERT_FALSE(scratch.empty());
  EXPECT_NEAR(static_cast<double>(carried.size()), static_cast<double>(scratch.size()), 0.05 * scratch.size());
  EXPECT_LT(plane_rmse(carried), 0.3 * kScale);
  EXPECT_NEAR(plane_rmse(carried), plane_rmse(scratch), 0.05 * kScale);
  // The points span the scaled scene: their x range is that of the scratch cloud.
  const auto x_range = [](const PointCloud& c) {
    float lo = std::numeric_limits<float>::max(), hi = -lo;
    for (const auto& p : c.points) {
      lo = std::min(lo, p.x());
      hi = std::max(hi, p.x());
    }
    return hi - lo;
  };
  EXPECT_NEAR(x_range(carried), x_range(scratch), 0.05 * x_range(scratch));
}

TEST(Densifier, DegenerateKeyframesAreReportedNotFatal) {
  const Scene s;
  auto bad = std::make_shared<MapSnapshot>(*s.full);
  bad->keyframes.modify(bad->keyframe_order[2], [](MapSnapshot::KeyframeView& kf) {
    kf.T_w_c.translation().x() = std::numeric_limits<double>::quiet_NaN();
  });
  bad->keyframes.modify(bad->keyframe_order[3], [](MapSnapshot::KeyframeView& kf) {
    kf.T_w_c.linear()(1, 1) = std::numeric_limits<double>::infinity();
  });
  Densifier d(DensifyConfig{}, s.cam, std::make_shared<NccMatcher>(NccOptions{}));
  d.add_snapshot(bad);
  const PointCloud c = d.finish();
  EXPECT_FALSE(c.empty());
  EXPECT_LT(plane_rmse(c), 0.3);
  const auto why = d.graph_rejections();
  ASSERT_GE(why.size(), 2u);
  EXPECT_NE(why[0].find("non-finite"), std::string::npos) << why[0];

  // A map without landmarks has no depth: nothing to densify, with reasons.
  auto empty = std::make_shared<MapSnapshot>(*s.full);
  empty->landmarks.clear();
  empty->map_id += 1;
  d.add_snapshot(empty);
  EXPECT_TRUE(d.finish().empty());
  EXPECT_FALSE(d.graph_rejections().empty());
  EXPECT_THROW(Densifier(DensifyConfig{}, s.cam, nullptr), InputError);
}

TEST(Densifier, BackgroundThreadIsNicedInAOneThreadArenaAndCallsTheHook) {
  const Scene s;
  DensifyConfig c;
  c.background_nice = 4;
  Densifier d(c, s.cam, std::make_shared<NccMatcher>(NccOptions{}));
  std::mutex m;
  std::condition_variable cv;
  int calls = 0, nice = -100, concurrency = 0;
  pid_t tid = 0;
  d.set_update_hook([&](const std::atomic<bool>&) {
    std::lock_guard lock(m);
    ++calls;
    tid = gettid();
    errno = 0;
    nice = getpriority(PRIO_PROCESS, static_cast<id_t>(tid));
    concurrency = tbb::this_task_arena::max_concurrency();
    cv.notify_all();
  });
  for (std::size_t n = 1; n <= s.full->keyframe_order.size(); ++n) d.add_snapshot(s.first(n));
  for (int i = 0; i < kSettleSnapshots; ++i) d.add_snapshot(s.full);
  {
    std::unique_lock lock(m);
    ASSERT_TRUE(cv.wait_for(lock, test::bound(std::chrono::seconds(60)), [&] { return calls > 0; }))
        << "the hook never ran; " << d.stats().pairs_done << " pairs done";
    EXPECT_NE(tid, gettid());
    EXPECT_EQ(nice, std::min(19, getpriority(PRIO_PROCESS, 0) + 4));
    EXPECT_EQ(concurrency, 1);
  }
  EXPECT_GT(d.stats().pairs_done, 0u);
  EXPECT_GT(d.voxel_size(), 0.0);
  // finish() has the background thread's work done already, or does the rest itself.
  const PointCloud out = d.finish();
  EXPECT_FALSE(out.empty());
  EXPECT_EQ(d.stats().pairs_pending, 0u);
}

// A sweep that outpaces the pairs keeps pairs waiting; the hook (which post-processes the growing
// cloud the server publishes) then still runs once its cloud is update_max_age_ms old, and new
// pairs do not interrupt it. With 0 it runs only when no pair waits. Every keyframe in the cloud
// gets a published lag, by a hook run or by finish().
TEST(Densifier, GrowingCloudIsPostProcessedWhilePairsWaitOnceItIsOld) {
  const Scene s;
  for (const int max_age : {1, 0}) {
    DensifyConfig c;
    c.update_max_age_ms = max_age;
    Densifier d(c, s.cam, std::make_shared<NccMatcher>(NccOptions{}));
    std::atomic<int> calls{0};
    d.set_update_hook([&](const std::atomic<bool>&) {
      ++calls;
      // Long enough for add_snapshot() to schedule more pairs meanwhile.
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    });
    for (std::size_t n = 1; n <= s.full->keyframe_order.size(); ++n) d.add_snapshot(s.first(n));
    for (int i = 0; i < kSettleSnapshots; ++i) d.add_snapshot(s.full);
    const auto deadline = std::chrono::steady_clock::now() + test::bound(std::chrono::seconds(60));
    while (calls.load() == 0 && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    ASSERT_GT(calls.load(), 0) << "max age " << max_age << ": the hook never ran";
    EXPECT_FALSE(d.finish().empty());
    const DensifyStats st = d.stats();
    if (max_age > 0) {
      EXPECT_GE(st.hook_runs_forced, 1u) << "the hook ran while pairs waited";
    } else {
      EXPECT_EQ(st.hook_runs_forced, 0u);
    }
    EXPECT_EQ(st.hook_runs, static_cast<std::size_t>(calls.load()));
    EXPECT_FALSE(st.cloud_lag_ms.empty());
    EXPECT_EQ(st.published_lag_ms.size(), st.cloud_lag_ms.size()) << "every fused keyframe published once";
  }
}

// With two background threads the hook starts only when no pair waits or runs. A keyframe that
// arrives while it runs is densified by the other thread, whose fusion makes the hook due again,
// and it must then wait for the running hook rather than run a second one beside it (which would
// block on the tiled post-processor's lock and hold up its pairs). So: all keyframes but the last,
// until the densifier falls idle and starts the hook (which then takes its time, whatever the
// interrupt says); then the last keyframe, whose pairs run beside it; then the hook once more.
TEST(Densifier, TwoBackgroundThreadsRunTheHookOneAtATime) {
  const Scene s;
  DensifyConfig c;
  c.threads = 2;
  Densifier d(c, s.cam, std::make_shared<NccMatcher>(NccOptions{}));
  std::atomic<int> active{0}, most{0}, calls{0};
  d.set_update_hook([&](const std::atomic<bool>&) {
    const int now = ++active;
    int seen = most.load();
    while (now > seen && !most.compare_exchange_weak(seen, now)) {
    }
    ++calls;
    // Long enough for the other thread to finish a pair and its fusion meanwhile.
    std::this_thread::sleep_for(test::bound(std::chrono::milliseconds(300)));
    --active;
  });
  const std::size_t n = s.full->keyframe_order.size();
  ASSERT_GE(n, 3u);
  auto wait_for_calls = [&](int want) {
    const auto deadline = std::chrono::steady_clock::now() + test::bound(std::chrono::seconds(60));
    while (calls.load() < want && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    return calls.load() >= want;
  };
  for (std::size_t k = 1; k < n; ++k) d.add_snapshot(s.first(k));
  for (int i = 0; i < kSettleSnapshots; ++i) d.add_snapshot(s.first(n - 1));
  ASSERT_TRUE(wait_for_calls(1)) << "the hook never ran; " << d.stats().pairs_done << " pairs done";
  const std::size_t pairs_before = d.stats().pairs_done;
  for (int i = 0; i <= kSettleSnapshots; ++i) d.add_snapshot(s.full);
  EXPECT_TRUE(wait_for_calls(2)) << d.stats().pairs_done << " pairs done";
  EXPECT_FALSE(d.finish().empty());
  EXPECT_GT(d.stats().pairs_done, pairs_before);
  EXPECT_EQ(most.load(), 1);
}

}  // namespace
}  // namespace qdslam
