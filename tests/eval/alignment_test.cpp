// Umeyama and Horn absolute orientation: exact recovery, mutual agreement, degenerate inputs.
#include "core/eval/alignment.hpp"

#include <gtest/gtest.h>

#include <random>

#include "core/base/error.hpp"
#include "test_shapes.hpp"

namespace qdslam {
namespace {

std::vector<Eigen::Vector3d> random_points(std::size_t n, unsigned seed, double spread = 10.0) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-spread, spread);
  std::vector<Eigen::Vector3d> p(n);
  for (auto& x : p) x = Eigen::Vector3d(u(rng), u(rng), 0.3 * u(rng));
  return p;
}

std::vector<Eigen::Vector3d> transformed(const Sim3& T, const std::vector<Eigen::Vector3d>& p) {
  std::vector<Eigen::Vector3d> out;
  for (const auto& x : p) out.push_back(T * x);
  return out;
}

void expect_sim3_near(const Sim3& a, const Sim3& b, double tol) {
  EXPECT_NEAR(a.s, b.s, tol);
  EXPECT_LT((a.R - b.R).cwiseAbs().maxCoeff(), tol);
  EXPECT_LT((a.t - b.t).cwiseAbs().maxCoeff(), tol);
}

TEST(Alignment, UmeyamaRecoversExactSim3) {
  const Sim3 truth = test::make_sim3(2.5, {0.3, -1.0, 0.4}, 1.1, {4.0, -2.0, 7.5});
  const auto src = random_points(50, 1);
  expect_sim3_near(umeyama_alignment(src, transformed(truth, src)), truth, 1e-9);
}

TEST(Alignment, HornRecoversExactSim3FromThreePoints) {
  const Sim3 truth = test::make_sim3(0.37, {1.0, 2.0, -0.5}, -2.4, {-1.0, 0.5, 3.0});
  const std::vector<Eigen::Vector3d> src = {{0, 0, 0}, {10, 0, 1}, {2, 7, -3}};
  expect_sim3_near(horn_alignment(src, transformed(truth, src)), truth, 1e-9);
}

TEST(Alignment, HornAndUmeyamaAgreeOnNoisyData) {
  const Sim3 truth = test::make_sim3(1.7, {0.0, 0.2, 1.0}, 0.6, {1.0, 2.0, 3.0});
  const auto src = random_points(200, 2);
  auto dst = transformed(truth, src);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.5);
  for (auto& p : dst) p += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  const Sim3 u = umeyama_alignment(src, dst);
  const Sim3 h = horn_alignment(src, dst);
  expect_sim3_near(u, h, 1e-9);
  // Noise moves the optimum away from the truth, but not far with 200 points.
  EXPECT_NEAR(u.s, truth.s, 0.02);
  const Sim3 u_rigid = umeyama_alignment(src, dst, false);
  const Sim3 h_rigid = horn_alignment(src, dst, false);
  EXPECT_EQ(u_rigid.s, 1.0);
  expect_sim3_near(u_rigid, h_rigid, 1e-9);
}

TEST(Alignment, Se3ModeOnRigidMotionKeepsUnitScale) {
  const Sim3 truth = test::make_sim3(1.0, {1.0, 1.0, 0.0}, 0.9, {0.1, -0.2, 0.3});
  const auto src = random_points(10, 4);
  const Sim3 T = umeyama_alignment(src, transformed(truth, src), false);
  expect_sim3_near(T, truth, 1e-9);
}

TEST(Alignment, MirroredSetsGiveProperRotation) {
  const auto src = random_points(30, 5);
  std::vector<Eigen::Vector3d> dst;
  for (const auto& p : src) dst.emplace_back(-p.x(), p.y(), p.z());
  for (const Sim3& T : {umeyama_alignment(src, dst), horn_alignment(src, dst)}) {
    EXPECT_NEAR(T.R.determinant(), 1.0, 1e-12);
  }
  expect_sim3_near(umeyama_alignment(src, dst), horn_alignment(src, dst), 1e-9);
}

TEST(Alignment, PlanarPointsAreEnough) {
  const Sim3 truth = test::make_sim3(3.0, {0.2, 0.1, 1.0}, 0.4, {1, 1, 1});
  std::vector<Eigen::Vector3d> src = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
  expect_sim3_near(umeyama_alignment(src, transformed(truth, src)), truth, 1e-9);
  expect_sim3_near(horn_alignment(src, transformed(truth, src)), truth, 1e-9);
}

TEST(Alignment, DegenerateInputsAreInputErrors) {
  const std::vector<Eigen::Vector3d> two = {{0, 0, 0}, {1, 0, 0}};
  EXPECT_THROW(umeyama_alignment(two, two), InputError);
  EXPECT_THROW(horn_alignment(two, two), InputError);
  const std::vector<Eigen::Vector3d> line = {{0, 0, 0}, {1, 1, 1}, {2, 2, 2}, {5, 5, 5}};
  EXPECT_THROW(umeyama_alignment(line, line), InputError);
  EXPECT_THROW(horn_alignment(line, line), InputError);
  const std::vector<Eigen::Vector3d> same(5, Eigen::Vector3d(3, 4, 5));
  const auto spread = random_points(5, 6);
  EXPECT_THROW(umeyama_alignment(same, spread), InputError);
  EXPECT_THROW(umeyama_alignment(spread, same), InputError);
  const std::vector<Eigen::Vector3d> three = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  EXPECT_THROW(umeyama_alignment(three, two), InputError);
  try {
    umeyama_alignment(line, line);
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("collinear"), std::string::npos) << e.what();
  }
}

TEST(Alignment, JsonHasScaleRotationTranslation) {
  const Sim3 T = test::make_sim3(2.0, {0, 0, 1}, 0.5, {1, 2, 3});
  const nlohmann::json j = T;
  EXPECT_DOUBLE_EQ(j.at("scale").get<double>(), 2.0);
  EXPECT_DOUBLE_EQ(j.at("translation").at(2).get<double>(), 3.0);
  EXPECT_DOUBLE_EQ(j.at("matrix").at(3).at(3).get<double>(), 1.0);
  EXPECT_NEAR(j.at("matrix").at(0).at(0).get<double>(), 2.0 * std::cos(0.5), 1e-15);
}

}  // namespace
}  // namespace qdslam
