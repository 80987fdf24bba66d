// Sim3 RANSAC between two cameras' views of the same landmarks.
#include "core/loop/sim3_solver.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

namespace qdslam {
namespace {

constexpr double kF = 500.0;

Eigen::Vector2d normalised(const Eigen::Vector3d& p) { return {p.x() / p.z(), p.y() / p.z()}; }

struct Scene {
  Sim3 S12;
  std::vector<Sim3Pair> pairs;
  std::size_t outliers = 0;
};

// Landmarks in front of camera 2; camera 1 sees them through S12; a fraction are wrong matches.
Scene make_scene(double outlier_fraction, unsigned seed) {
  Scene s;
  s.S12.s = 1.7;
  s.S12.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1.0, -0.1).normalized()).toRotationMatrix();
  s.S12.t = Eigen::Vector3d(0.2, -0.1, 0.5);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> px(0.0, 0.5);
  for (int i = 0; i < 120; ++i) {
    const Eigen::Vector3d p2(u(rng), u(rng), 4.0 + u(rng));
    Eigen::Vector3d p1 = s.S12 * p2;
    Sim3Pair pair;
    pair.p2 = p2;
    pair.xn2 = normalised(p2) + Eigen::Vector2d(px(rng), px(rng)) / kF;
    if (i < static_cast<int>(outlier_fraction * 120)) {
      p1 = s.S12 * Eigen::Vector3d(u(rng), u(rng), 4.0 + u(rng));  // a wrong match: another point
      ++s.outliers;
    }
    pair.p1 = p1;
    pair.xn1 = normalised(s.S12 * p2) + Eigen::Vector2d(px(rng), px(rng)) / kF;
    s.pairs.push_back(pair);
  }
  return s;
}

Sim3Options options() {
  Sim3Options o;
  o.fx = o.fy = kF;
  o.iterations = 200;
  o.min_inliers = 20;
  return o;
}

TEST(Sim3Solver, RecoversTheSimilarityDespiteWrongMatches) {
  const Scene s = make_scene(0.4, 3);
  const Sim3Result r = estimate_sim3(s.pairs, options());
  ASSERT_TRUE(r.ok);
  EXPECT_NEAR(r.S12.s, s.S12.s, 0.02);
  EXPECT_LT((r.S12.R - s.S12.R).norm(), 0.01);
  EXPECT_LT((r.S12.t - s.S12.t).norm(), 0.02);
  // Every correct pair is an inlier, no wrong one is.
  EXPECT_EQ(r.inliers.size(), s.pairs.size() - s.outliers);
  for (int i : r.inliers) EXPECT_GE(static_cast<std::size_t>(i), s.outliers);
}

TEST(Sim3Solver, IsDeterministicForASeed) {
  const Scene s = make_scene(0.5, 5);
  const Sim3Result a = estimate_sim3(s.pairs, options());
  const Sim3Result b = estimate_sim3(s.pairs, options());
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.inliers, b.inliers);
  EXPECT_EQ(a.S12.s, b.S12.s);
}

TEST(Sim3Solver, RejectsMatchesThatAgreeOnNothing) {
  Scene s = make_scene(1.0, 9);  // every pair wrong
  const Sim3Result r = estimate_sim3(s.pairs, options());
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.inliers.empty());
}

TEST(Sim3Solver, NeedsAtLeastMinInliersPairs) {
  Scene s = make_scene(0.0, 11);
  s.pairs.resize(10);
  EXPECT_FALSE(estimate_sim3(s.pairs, options()).ok);
  s.pairs.resize(2);
  EXPECT_FALSE(estimate_sim3(s.pairs, options()).ok);
}

TEST(Sim3Solver, InlierTestChecksBothImages) {
  const Scene s = make_scene(0.0, 13);
  Sim3Pair p = s.pairs.front();
  EXPECT_TRUE(sim3_inlier(s.S12, p, kF, kF, 9.21));
  p.xn2 += Eigen::Vector2d(10.0 / kF, 0.0);  // 10 px off in image 2 only
  EXPECT_FALSE(sim3_inlier(s.S12, p, kF, kF, 9.21));
  p = s.pairs.front();
  p.p1.z() = -p.p1.z();  // behind camera 1
  EXPECT_FALSE(sim3_inlier(s.S12, p, kF, kF, 9.21));
}

}  // namespace
}  // namespace qdslam
