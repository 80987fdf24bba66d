// Fusion: per-pixel merging of several pairs' depths (agreeing ones averaged, disagreeing ones
// dropped), the multi-view consistency check, and the voxel hash (duplicates of two keyframes merge into one point per cell, a
// removed contribution leaves exactly the previous cloud, normals face the camera).
#include <gtest/gtest.h>

#include <random>

#include <algorithm>
#include <map>

#include "core/base/error.hpp"
#include "core/dense/fusion.hpp"
#include "dense/dense_test_scene.hpp"

namespace qdslam {
namespace {

TEST(FuseReferenceDepths, AveragesAgreeingAndDropsDisagreeingDepths) {
  const int w = 10, h = 10;
  const std::vector<DepthSample> a = {{0, 100.0f, 0.9f}, {1, 100.0f, 0.9f}, {2, 100.0f, 0.8f}, {3, 50.0f, 0.7f}};
  const std::vector<DepthSample> b = {{0, 100.5f, 0.9f}, {1, 110.0f, 0.9f}, {2, 100.3f, 0.8f}};
  const std::vector<DepthSample> c = {{0, 100.2f, 0.9f}, {2, 130.0f, 0.8f}, {99, 20.0f, 0.5f}};
  const std::vector<std::span<const DepthSample>> pairs = {a, b, c};
  const DepthMap d = fuse_reference_depths(pairs, w, h);
  ASSERT_EQ(d.depth.size(), 100u);
  EXPECT_NEAR(d.depth[0], (100.0 + 100.5 + 100.2) / 3.0, 1e-4);
  EXPECT_EQ(d.support[0], 3);
  EXPECT_NEAR(d.score_sum[0], 2.7f, 1e-5);
  EXPECT_EQ(d.depth[1], 0.0f) << "100 vs 110 disagree: dropped";
  EXPECT_NEAR(d.depth[2], 100.15, 1e-4);  // 130 rejected, the two others averaged
  EXPECT_EQ(d.support[2], 2);
  EXPECT_EQ(d.support[3], 1);
  EXPECT_EQ(d.depth[99], 20.0f);
  EXPECT_EQ(d.valid, 4u);
}

TEST(FuseReferenceDepths, SinglePairPassesThrough) {
  const std::vector<DepthSample> a = {{5, 80.0f, 0.6f}, {6, 0.0f, 0.6f}, {500, 3.0f, 0.5f}};
  const std::vector<std::span<const DepthSample>> pairs = {a};
  const DepthMap d = fuse_reference_depths(pairs, 10, 10);
  ASSERT_EQ(d.valid, 1u);  // zero depth and out-of-image pixel dropped
  EXPECT_EQ(d.depth[5], 80.0f);
}

// The exact depth map of a keyframe looking at the plane (every `step`-th pixel), plus `bias` mm.
DepthMap plane_depths(const test::PlaneScene& s, const SE3d& T, int step = 1, float bias = 0.0f) {
  const auto& k = s.intrinsics();
  DepthMap d;
  d.width = k.width;
  d.height = k.height;
  d.depth.assign(static_cast<std::size_t>(k.width * k.height), 0.0f);
  d.score_sum.assign(d.depth.size(), 0.9f);
  d.support.assign(d.depth.size(), 1);
  for (int y = 0; y < k.height; y += step)
    for (int x = 0; x < k.width; x += step) {
      d.depth[static_cast<std::size_t>(y * k.width + x)] = static_cast<float>(s.depth(T, x, y)) + bias;
      ++d.valid;
    }
  return d;
}

// Every valid pixel of a depth map as a point (no consistency check).
std::vector<ConsistentPoint> all_points(const DepthMap& d) {
  std::vector<ConsistentPoint> p;
  for (std::size_t i = 0; i < d.depth.size(); ++i)
    if (d.depth[i] > 0.0f) p.push_back({static_cast<std::uint32_t>(i), d.depth[i], 0.9f, 1, 1});
  return p;
}

// A plane 60 mm below three keyframes 6 mm apart, looking down (the consistency tests' set-up).
class ConsistentPoints : public ::testing::Test {
 protected:
  const test::PlaneScene scene{test::test_intrinsics(), 60.0, 2.0};
  const PinholeCamera cam{scene.intrinsics()};
  const RayTable rays{cam};
  const SE3d T1 = test::looking_down({0, 0, 100}), T2 = test::looking_down({6, 0, 100}),
             T3 = test::looking_down({-6, 0, 100});
};

TEST_F(ConsistentPoints, KeepsConfirmedAveragedDepthsAndDropsContradictedOnes) {
  DepthMap ref = plane_depths(scene, T1);
  // Wrong depths in the reference: 5 mm too near (a neighbour sees through it), 5 mm too far
  // (hidden for the neighbours, but nobody confirms it).
  const std::size_t near_px = 120 * 320 + 100, far_px = 100 * 320 + 200;
  ref.depth[near_px] -= 5.0f;
  ref.depth[far_px] += 5.0f;
  const DepthMap n2 = plane_depths(scene, T2, 1, 0.3f), n3 = plane_depths(scene, T3, 1, -0.3f);
  const std::vector<DepthView> nbs = {{&n2, &rays, &cam, T2}, {&n3, &rays, &cam, T3}};
  const auto pts = consistent_points({&ref, &rays, &cam, T1}, nbs);
  std::map<std::uint32_t, ConsistentPoint> by;
  for (const auto& p : pts) by[p.pixel] = p;
  EXPECT_FALSE(by.count(near_px));
  EXPECT_FALSE(by.count(far_px));
  // A pixel the three maps see: averaged; the +-0.3 mm biases of the neighbours (within the
  // default 0.4 % at this depth) cancel.
  const std::size_t centre = 120 * 320 + 160;
  ASSERT_TRUE(by.count(centre));
  EXPECT_EQ(by[centre].views, 3);
  EXPECT_EQ(by[centre].samples, 3);
  EXPECT_NEAR(by[centre].depth, scene.depth(T1, 160, 120), 0.05);
  // Without neighbours nothing can be checked: everything is kept.
  EXPECT_EQ(consistent_points({&ref, &rays, &cam, T1}, {}).size(), ref.valid);
  // A neighbour 3 % off everywhere contradicts or fails to confirm every point it sees.
  const DepthMap off = plane_depths(scene, T2, 1, 3.0f);
  const std::vector<DepthView> bad = {{&off, &rays, &cam, T2}};
  EXPECT_LT(consistent_points({&ref, &rays, &cam, T1}, bad).size(), ref.valid / 4);
}

// Where two neighbours see a point, one agreeing is not enough by default: the other must agree
// too (it does not contradict: it sees a nearer surface there, which is neutral). With
// min_agreeing 1 the single agreement keeps it, as where only one neighbour sees it at all.
TEST_F(ConsistentPoints, TwoObserversMustBothAgreeByDefault) {
  const DepthMap ref = plane_depths(scene, T1);
  const DepthMap agrees = plane_depths(scene, T2);
  const DepthMap nearer = plane_depths(scene, T3, 1, -4.0f);  // 4 % nearer: neither agrees nor contradicts
  const std::vector<DepthView> both = {{&agrees, &rays, &cam, T2}, {&nearer, &rays, &cam, T3}};
  const std::vector<DepthView> one = {{&agrees, &rays, &cam, T2}};
  const DepthView r{&ref, &rays, &cam, T1};
  const std::size_t centre = 120 * 320 + 160;
  auto has_centre = [&](const std::vector<ConsistentPoint>& pts) {
    return std::any_of(pts.begin(), pts.end(), [&](const ConsistentPoint& p) { return p.pixel == centre; });
  };
  EXPECT_FALSE(has_centre(consistent_points(r, both)));
  EXPECT_TRUE(has_centre(consistent_points(r, both, kConsistencyRelative, 1)));
  EXPECT_TRUE(has_centre(consistent_points(r, one)));
  const auto kept = consistent_points(r, one);
  EXPECT_GT(kept.size(), ref.valid / 2);
  EXPECT_TRUE(consistent_points(r, both).size() < kept.size() / 10) << "only pixels the nearer map does not see";
}

// Three or more observers: three must agree by default (kMinAgreeingViews), so two agreeing
// neighbours beside one that neither agrees nor contradicts are not enough.
TEST_F(ConsistentPoints, ThreeObserversMustAllAgreeByDefault) {
  const SE3d T4 = test::looking_down({0, 6, 100});
  const DepthMap ref = plane_depths(scene, T1);
  const DepthMap agrees = plane_depths(scene, T2), agrees_too = plane_depths(scene, T4);
  const DepthMap nearer = plane_depths(scene, T3, 1, -4.0f);
  const std::vector<DepthView> three = {
      {&agrees, &rays, &cam, T2}, {&agrees_too, &rays, &cam, T4}, {&nearer, &rays, &cam, T3}};
  const std::vector<DepthView> two_agree = {{&agrees, &rays, &cam, T2}, {&agrees_too, &rays, &cam, T4}};
  const DepthView r{&ref, &rays, &cam, T1};
  const std::size_t centre = 120 * 320 + 160;
  auto has_centre = [&](const std::vector<ConsistentPoint>& pts) {
    return std::any_of(pts.begin(), pts.end(), [&](const ConsistentPoint& p) { return p.pixel == centre; });
  };
  ASSERT_EQ(kMinAgreeingViews, 3);
  EXPECT_FALSE(has_centre(consistent_points(r, three)));
  EXPECT_TRUE(has_centre(consistent_points(r, three, kConsistencyRelative, 2)));
  EXPECT_TRUE(has_centre(consistent_points(r, two_agree)));  // two observers: both agreeing is enough
}

// Depth maps with Gaussian noise of a known standard deviation and the same predicted sigma
// everywhere: the measured noise scale is the ratio of the two, and the bound follows it, so a
// noisier set of maps keeps about the same share of its points as a clean one (a fixed relative
// bound keeps fewer); the sigma written for a point is the scaled one.
DepthMap noisy_plane(const test::PlaneScene& s, const SE3d& T, double noise_sigma, float predicted_sigma,
                     unsigned seed) {
  DepthMap d = plane_depths(s, T);
  d.sigma.assign(d.depth.size(), predicted_sigma);
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, noise_sigma);
  for (float& z : d.depth)
    if (z > 0.0f) z = static_cast<float>(z + n(rng));
  return d;
}

TEST_F(ConsistentPoints, SigmaBoundFollowsTheMeasuredNoise) {
  struct Outcome {
    double scale = 0.0;
    std::size_t kept_sigma = 0, kept_relative = 0;
    double sigma_three = 0.0;  // mean sigma of the kept points all three maps measured
  };
  auto run = [&](double noise) {
    const DepthMap ref = noisy_plane(scene, T1, noise, 0.2f, 1), n2 = noisy_plane(scene, T2, noise, 0.2f, 2),
                   n3 = noisy_plane(scene, T3, noise, 0.2f, 3);
    const std::vector<DepthView> nbs = {{&n2, &rays, &cam, T2}, {&n3, &rays, &cam, T3}};
    const DepthView r{&ref, &rays, &cam, T1};
    Outcome o;
    const auto pts = consistent_points(r, nbs, 0.004, 2, 1.0, &o.scale);
    o.kept_sigma = pts.size();
    double sum = 0.0;
    int n = 0;
    for (const auto& p : pts)
      if (p.views == 3) {
        sum += p.sigma;
        ++n;
      }
    o.sigma_three = n > 0 ? sum / n : 0.0;
    o.kept_relative = consistent_points(r, nbs, 0.004, 2).size();
    return o;
  };
  // Predicted 0.2 mm, true 0.2 mm and 0.8 mm: scales ~1 and ~4 (the prediction is per depth; a
  // difference has sqrt(2) of it on both sides, so the ratio carries over). Both bounds lie above
  // kConsistencyFloor (0.15 mm at this depth).
  const Outcome clean = run(0.2), noisy = run(0.8);
  EXPECT_NEAR(clean.scale, 1.0, 0.1);
  EXPECT_NEAR(noisy.scale, 4.0, 0.4);
  // Within one scaled sigma of each difference (about two thirds of them, the two differences of
  // a pixel correlated through its own noise): the same share whatever the noise.
  const double valid = static_cast<double>(plane_depths(scene, T1).valid);
  const double clean_share = static_cast<double>(clean.kept_sigma) / valid;
  const double noisy_share = static_cast<double>(noisy.kept_sigma) / valid;
  EXPECT_GT(clean_share, 0.35);
  EXPECT_LT(clean_share, 0.8);
  EXPECT_NEAR(noisy_share, clean_share, 0.05);
  // The fixed bound (0.4 % of ~60 mm = 0.24 mm) keeps much of the clean map and little of the noisy.
  EXPECT_GT(clean.kept_relative, noisy.kept_relative * 2);
  // A point's sigma: three depths of 0.2 mm predicted, averaged, times the scale.
  EXPECT_NEAR(clean.sigma_three, clean.scale * 0.2 / std::sqrt(3.0), 0.01);
  EXPECT_NEAR(noisy.sigma_three, noisy.scale * 0.2 / std::sqrt(3.0), 0.04);
}

// Maps without sigmas (older callers, interpolated depths) fall back to the relative bound.
TEST_F(ConsistentPoints, DepthsWithoutSigmaUseTheRelativeBound) {
  const DepthMap ref = plane_depths(scene, T1);
  const DepthMap n2 = plane_depths(scene, T2, 1, 0.3f), n3 = plane_depths(scene, T3, 1, -0.3f);
  const std::vector<DepthView> nbs = {{&n2, &rays, &cam, T2}, {&n3, &rays, &cam, T3}};
  const DepthView r{&ref, &rays, &cam, T1};
  double scale = 0.0;
  const auto with = consistent_points(r, nbs, kConsistencyRelative, 2, 3.0, &scale);
  const auto without = consistent_points(r, nbs, kConsistencyRelative, 2);
  EXPECT_EQ(with.size(), without.size());
  EXPECT_EQ(scale, 1.0);
  for (const auto& p : with) EXPECT_EQ(p.sigma, 0.0f);
}

// The voxel cloud writes each cell's sigma (the weighted mean of its samples').
TEST(DropUncertainPoints, DropsThePointsFarAboveTheMedianRelativeSigma) {
  std::vector<ConsistentPoint> pts;
  auto add = [&pts](std::uint32_t pixel, float depth, float sigma) {
    ConsistentPoint c;
    c.pixel = pixel;
    c.depth = depth;
    c.sigma = sigma;
    c.views = 2;
    pts.push_back(c);
  };
  // Relative sigmas 0.001 (x5, at two depths), 0.0019, 0.0021, 0.01; one of unknown sigma.
  for (std::uint32_t i = 0; i < 5; ++i) add(i, i % 2 ? 2.0f : 1.0f, i % 2 ? 0.002f : 0.001f);
  add(5, 1.0f, 0.0019f);
  add(6, 2.0f, 0.0042f);
  add(7, 1.0f, 0.01f);
  add(8, 1.0f, 0.0f);
  std::vector<ConsistentPoint> kept = pts;
  drop_uncertain_points(kept, 2.0);  // median 0.001: the bound is 0.002 of the depth
  std::vector<std::uint32_t> pixels;
  for (const auto& c : kept) pixels.push_back(c.pixel);
  EXPECT_EQ(pixels, (std::vector<std::uint32_t>{0, 1, 2, 3, 4, 5, 8}));
  kept = pts;
  drop_uncertain_points(kept, 0.0);
  EXPECT_EQ(kept.size(), pts.size());
  std::vector<ConsistentPoint> unknown(3);
  for (auto& c : unknown) c.depth = 1.0f;
  drop_uncertain_points(unknown, 2.0);
  EXPECT_EQ(unknown.size(), 3u);
}

TEST(VoxelCloud, WritesTheSigmaOfItsSamples) {
  const test::PlaneScene scene{test::test_intrinsics(), 60.0, 2.0};
  const PinholeCamera cam(scene.intrinsics());
  const RayTable rays(cam);
  const SE3d T = test::looking_down({0, 0, 100});
  DepthMap d = plane_depths(scene, T, 4);
  std::vector<ConsistentPoint> pts = all_points(d);
  for (auto& p : pts) p.sigma = 0.25f;
  VoxelCloud v(0.5);
  KeyframeSurface surf;
  surf.points = pts;
  surf.rays = &rays;
  surf.T_w_c = T;
  v.add(surf);
  const PointCloud c = v.cloud();
  const auto it = std::find_if(c.scalars.begin(), c.scalars.end(), [](const ScalarField& f) { return f.name == "sigma"; });
  ASSERT_NE(it, c.scalars.end());
  ASSERT_EQ(it->values.size(), c.size());
  for (float s : it->values) EXPECT_NEAR(s, 0.25f, 1e-5f);
}

TEST(VoxelCloud, MergesDuplicatesOfTwoKeyframesAndRemovesExactly) {
  const test::PlaneScene scene(test::test_intrinsics(), 60.0, 2.0);
  const PinholeCamera cam(scene.intrinsics());
  const RayTable rays(cam);
  const SE3d T1 = test::looking_down({0, 0, 100}), T2 = test::looking_down({3, 0, 100});
  const DepthMap d1 = plane_depths(scene, T1), d2 = plane_depths(scene, T2);
  const auto p1 = all_points(d1), p2 = all_points(d2);
  const double footprint = 100.0 / scene.intrinsics().fx;
  VoxelCloud v(DensifyConfig{}.voxel_footprints * footprint);
  const auto c1 = v.add({p1, &rays, T1, {}, {}, 1});
  const PointCloud one = v.cloud();
  const auto c2 = v.add({p2, &rays, T2, {}, {}, 2});
  const PointCloud two = v.cloud();
  // Each point names the keyframe that weighs most in its cell (the first on a tie); removing
  // that keyframe leaves the cell without a creator.
  const ScalarField* creators = two.scalar(kKeyframeScalar);
  ASSERT_NE(creators, nullptr);
  ASSERT_EQ(creators->values.size(), two.size());
  std::map<float, std::size_t> by_creator;
  for (float k : creators->values) ++by_creator[k];
  EXPECT_GT(by_creator[1.0f], two.size() / 2);
  EXPECT_GT(by_creator[2.0f], 0u) << "cells only keyframe 2 reached";
  EXPECT_EQ(by_creator.count(-1.0f), 0u);
  // Two nearly identical views: far fewer than twice the points (one per cell, not per pixel).
  EXPECT_LT(two.size(), static_cast<std::size_t>(1.2 * static_cast<double>(one.size())));
  EXPECT_LT(one.size(), p1.size());
  const ScalarField* views = two.scalar("views");
  ASSERT_NE(views, nullptr);
  std::size_t both = 0;
  for (float f : views->values) both += f == 2.0f;
  EXPECT_GT(both, two.size() / 2);
  for (std::size_t i = 0; i < two.size(); ++i) {
    EXPECT_NEAR(two.points[i].z(), 0.0f, 1e-3);  // on the plane
    EXPECT_GT(two.normals[i].z(), 0.99f);        // facing up, towards the cameras
  }
  ASSERT_NE(two.scalar("confidence"), nullptr);
  ASSERT_NE(two.scalar("support"), nullptr);
  v.remove(c2);
  const PointCloud back = v.cloud();
  ASSERT_EQ(back.size(), one.size());
  for (float k : back.scalar(kKeyframeScalar)->values) EXPECT_EQ(k, 1.0f) << "keyframe 1 created them and stays";
  for (std::size_t i = 0; i < one.size(); ++i) EXPECT_LT((back.points[i] - one.points[i]).norm(), 1e-4);
  v.remove(c1);
  EXPECT_EQ(v.size(), 0u);
  EXPECT_TRUE(v.cloud().empty());
  // Re-adding after removal (emptied cells are reused) gives the first cloud again.
  v.add({p1, &rays, T1, {}, {}});
  EXPECT_EQ(v.cloud().size(), one.size());
  EXPECT_THROW(VoxelCloud(0.0), InputError);
}

TEST(VoxelCloud, GrowsPastItsInitialCapacity) {
  VoxelCloud v(0.01);
  const test::PlaneScene scene(test::test_intrinsics(640, 480, 600.0), 60.0, 2.0);
  const PinholeCamera cam(scene.intrinsics());
  const RayTable rays(cam);
  const SE3d T = test::looking_down({0, 0, 100});
  const DepthMap d = plane_depths(scene, T);
  const auto p = all_points(d);
  v.add({p, &rays, T, {}, {}});
  EXPECT_GT(v.size(), 200000u);  // several times the initial 65536 slots
  EXPECT_EQ(v.cloud().size(), v.size());
}

TEST(VoxelCloud, KeepsColourAndGrey) {
  const test::PlaneScene scene(test::test_intrinsics(64, 48, 60.0), 60.0, 2.0);
  const PinholeCamera cam(scene.intrinsics());
  const RayTable rays(cam);
  const SE3d T = test::looking_down({0, 0, 100});
  const DepthMap d = plane_depths(scene, T, 4);
  const auto p = all_points(d);
  VoxelCloud v(0.5);
  v.add({p, &rays, T, cv::Mat(48, 64, CV_8UC3, cv::Scalar(0, 100, 250)), {}});
  const PointCloud c = v.cloud();
  ASSERT_FALSE(c.empty());
  EXPECT_EQ(c.colors.front(), (Rgb{250, 100, 0}));
  VoxelCloud g(0.5);
  g.add({p, &rays, T, {}, cv::Mat(48, 64, CV_8UC1, cv::Scalar(77))});
  EXPECT_EQ(g.cloud().colors.front(), (Rgb{77, 77, 77}));
}

}  // namespace
}  // namespace qdslam
