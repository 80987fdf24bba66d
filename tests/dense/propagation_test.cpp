// Best-first propagation on a textured plane pair: every pixel of either image is matched at most
// once, every propagated match is within beta of the disparity of an earlier match in its
// neighbourhood, the result covers the overlap, and it does not leak into a textureless region.
#include <gtest/gtest.h>

#include <map>
#include <set>

#include "core/dense/feature_densify.hpp"
#include "core/dense/propagation.hpp"
#include "dense/dense_test_scene.hpp"
#include "plugins/ncc/ncc_matcher.hpp"

namespace qdslam {
namespace {

struct Fixture {
  CameraIntrinsics k = test::test_intrinsics();
  PinholeCamera cam{k};
  std::shared_ptr<const RayTable> rays = std::make_shared<const RayTable>(cam);
  test::PlaneScene scene{k};
  SE3d T1 = test::looking_down({0, 0, 100}, 10.0), T2 = test::looking_down({7, 1, 100}, 10.0);
  cv::Mat g1 = scene.render(T1, 1.0, 1), g2 = scene.render(T2, 1.0, 2);
};

PropagationResult run(const Fixture& f, const cv::Mat& g1, const cv::Mat& g2, const DensifyConfig& c,
                      std::size_t* feature_seeds = nullptr) {
  const PairGeometry geo(f.cam, f.cam, f.T2.inverse() * f.T1, f.rays, f.rays);
  const NccMatcher m(NccOptions{c.window, 0.0, 0.0});
  const auto pm = m.prepare(g1, {}, g2, {});
  const cv::Mat none;
  const PairContext ctx(geo, *pm, c, f.scene.depth(f.T1, f.k.cx, f.k.cy), none, none);
  RejectCounts counts;
  auto seeds = densify_features(ctx, test::grid_keypoints(f.k.width, f.k.height, 24), counts);
  if (feature_seeds) *feature_seeds = seeds.size();
  // Duplicate seeds of one pixel: only one may survive.
  if (!seeds.empty()) seeds.push_back(seeds.front());
  return propagate(ctx, seeds);
}

void check_invariants(const PropagationResult& r, const DensifyConfig& c) {
  std::set<std::pair<int, int>> first, second;
  std::map<std::pair<int, int>, std::size_t> index_of;
  for (std::size_t i = 0; i < r.matches.size(); ++i) {
    const auto& m = r.matches[i];
    EXPECT_TRUE(first.insert({m.first.x, m.first.y}).second) << "first pixel matched twice " << m.first;
    EXPECT_TRUE(second.insert({m.second.x, m.second.y}).second) << "second pixel matched twice " << m.second;
    index_of[{m.first.x, m.first.y}] = i;
    EXPECT_GT(m.score, c.tau);
  }
  const int radius = c.propagation_window / 2;
  std::size_t violations = 0;
  for (std::size_t i = r.seeds; i < r.matches.size(); ++i) {
    const auto& u = r.matches[i];
    const cv::Point du = u.first - u.second;
    bool parent = false;
    for (int oy = -radius; oy <= radius && !parent; ++oy)
      for (int ox = -radius; ox <= radius && !parent; ++ox) {
        const auto it = index_of.find({u.first.x + ox, u.first.y + oy});
        if (it == index_of.end() || it->second >= i) continue;
        const auto& m = r.matches[it->second];
        const cv::Point dm = m.first - m.second;
        parent = std::hypot(du.x - dm.x, du.y - dm.y) <= c.beta + 1e-9;
      }
    if (!parent) ++violations;
  }
  EXPECT_EQ(violations, 0u);
}

TEST(Propagation, MatchesEachPixelOnceWithinBeta) {
  const Fixture f;
  DensifyConfig c;
  std::size_t feature_seeds = 0;
  const auto r = run(f, f.g1, f.g2, c, &feature_seeds);
  EXPECT_EQ(r.seeds, feature_seeds);  // the duplicate seed was dropped
  EXPECT_GT(r.propagated, 30000u);
  EXPECT_EQ(r.matches.size(), r.seeds + r.propagated);
  check_invariants(r, c);
}

TEST(Propagation, ZeroBetaKeepsTheSeedDisparity) {
  const Fixture f;
  DensifyConfig c;
  c.beta = 0.0;
  const auto r = run(f, f.g1, f.g2, c);
  check_invariants(r, c);
  EXPECT_GT(r.propagated, 1000u);
}

TEST(Propagation, StopsAtTexturelessRegions) {
  const Fixture f;
  cv::Mat g1 = f.g1.clone(), g2 = f.g2.clone();
  // The right half of the plane (world x > 10 mm) is uniform in both views.
  for (auto [img, T] : {std::pair{&g1, f.T1}, std::pair{&g2, f.T2}}) {
    for (int y = 0; y < img->rows; ++y)
      for (int x = 0; x < img->cols; ++x) {
        const double z = f.scene.depth(T, x, y);
        const Eigen::Vector3d p = T * (Eigen::Vector3d((x - f.k.cx) / f.k.fx, (y - f.k.cy) / f.k.fy, 1.0) * z);
        if (p.x() > 10.0) img->at<std::uint8_t>(y, x) = 128;
      }
  }
  DensifyConfig c;
  const auto r = run(f, g1, g2, c);
  ASSERT_GT(r.propagated, 5000u);
  const int margin = c.window / 2 + 1;
  std::size_t inside = 0;
  for (const auto& m : r.matches) {
    // Pixels whose whole window is uniform in the first image cannot be matched.
    bool flat = true;
    for (int dy = -margin; dy <= margin && flat; ++dy)
      for (int dx = -margin; dx <= margin && flat; ++dx) {
        const int x = std::clamp(m.first.x + dx, 0, g1.cols - 1), y = std::clamp(m.first.y + dy, 0, g1.rows - 1);
        flat = g1.at<std::uint8_t>(y, x) == 128;
      }
    if (flat) ++inside;
  }
  EXPECT_EQ(inside, 0u);
}

}  // namespace
}  // namespace qdslam
