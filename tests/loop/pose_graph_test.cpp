// Sim3 pose-graph optimisation: consistent measurements are reproduced, and a loop edge spreads
// accumulated drift along the chain.
#include "core/loop/pose_graph.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

namespace qdslam {
namespace {

// World -> camera of a camera on a circle of radius 2 looking at its centre, k of n.
Sim3 circle_pose(int k, int n) {
  const double a = 2.0 * M_PI * k / n;
  const Eigen::Vector3d c(2.0 * std::cos(a), 2.0 * std::sin(a), 0.0);
  const Eigen::Vector3d z = (-c).normalized();
  const Eigen::Vector3d y(0, 0, 1);
  const Eigen::Vector3d x = y.cross(z);
  Eigen::Matrix3d R_w_c;
  R_w_c << x, y, z;
  Sim3 S;
  S.R = R_w_c.transpose();
  S.t = -(S.R * c);
  return S;
}

Eigen::Vector3d centre(const Sim3& S_c_w) { return S_c_w.inverse().t; }

Sim3 perturbation(double angle, double dt, double log_s) {
  Sim3 P;
  P.R = Eigen::AngleAxisd(angle, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  P.t = Eigen::Vector3d(dt, -dt, 0.5 * dt);
  P.s = std::exp(log_s);
  return P;
}

TEST(PoseGraph, ConsistentEdgesRecoverThePosesFromAPerturbedStart) {
  const int n = 12;
  std::unordered_map<KeyframeId, Sim3> truth, S;
  std::vector<PoseGraphEdge> edges;
  for (int k = 0; k < n; ++k) truth[static_cast<KeyframeId>(k)] = circle_pose(k, n);
  for (int k = 0; k < n; ++k) {
    const auto i = static_cast<KeyframeId>(k), j = static_cast<KeyframeId>((k + 1) % n);
    edges.push_back({i, j, truth[i] * truth[j].inverse()});
    S[i] = k == 0 ? truth[i] : perturbation(0.05 * k, 0.03 * k, 0.02 * k) * truth[i];
  }
  const PoseGraphReport rep = optimise_pose_graph(S, edges, {0}, 50);
  ASSERT_TRUE(rep.ok) << rep.message;
  EXPECT_EQ(rep.edges, n);
  EXPECT_LT(rep.final_cost, 1e-10);
  for (int k = 0; k < n; ++k) {
    const auto id = static_cast<KeyframeId>(k);
    EXPECT_LT((centre(S[id]) - centre(truth[id])).norm(), 1e-4) << k;
    EXPECT_NEAR(S[id].s, 1.0, 1e-4) << k;
  }
  EXPECT_EQ((S[0].t - truth[0].t).norm(), 0.0) << "the fixed vertex does not move";
}

TEST(PoseGraph, ALoopEdgeSpreadsScaleAndPoseDrift) {
  // Odometry that drifts in scale and heading: each measured step is the true one, slightly
  // rotated and shrunk. The loop edge (last -> first) is measured without drift.
  const int n = 24;
  std::unordered_map<KeyframeId, Sim3> truth, S;
  std::vector<PoseGraphEdge> edges;
  for (int k = 0; k < n; ++k) truth[static_cast<KeyframeId>(k)] = circle_pose(k, n);
  const Sim3 drift = perturbation(0.01, 0.0, -0.01);
  S[0] = truth[0];
  for (int k = 1; k < n; ++k) {
    const auto i = static_cast<KeyframeId>(k - 1), j = static_cast<KeyframeId>(k);
    const Sim3 measured_ji = drift * (truth[j] * truth[i].inverse());
    S[j] = measured_ji * S[i];
    edges.push_back({i, j, measured_ji.inverse()});
  }
  const auto last = static_cast<KeyframeId>(n - 1);
  const double before = (centre(S[last]) - centre(truth[last])).norm();
  edges.push_back({last, 0, truth[last] * truth[0].inverse()});
  const PoseGraphReport rep = optimise_pose_graph(S, edges, {0}, 50);
  ASSERT_TRUE(rep.ok) << rep.message;
  EXPECT_LT(rep.final_cost, rep.initial_cost);
  double worst = 0.0;
  for (int k = 0; k < n; ++k) {
    const auto id = static_cast<KeyframeId>(k);
    worst = std::max(worst, (centre(S[id]) - centre(truth[id])).norm());
  }
  const double after = (centre(S[last]) - centre(truth[last])).norm();
  EXPECT_GT(before, 0.2) << "the test needs real drift";
  EXPECT_LT(after, 0.1 * before);
  EXPECT_LT(worst, 0.5 * before);
}

TEST(PoseGraph, RefusesAGraphWithoutAFixedVertexOrEdges) {
  std::unordered_map<KeyframeId, Sim3> S{{0, circle_pose(0, 4)}, {1, circle_pose(1, 4)}};
  const auto copy = S;
  EXPECT_FALSE(optimise_pose_graph(S, {{0, 1, S[0] * S[1].inverse()}}, {7}, 10).ok);
  EXPECT_FALSE(optimise_pose_graph(S, {}, {0}, 10).ok);
  EXPECT_FALSE(optimise_pose_graph(S, {{0, 9, Sim3{}}}, {0}, 10).ok) << "edges to missing vertices are ignored";
  EXPECT_EQ((S[1].t - copy.at(1).t).norm(), 0.0);
}

}  // namespace
}  // namespace qdslam
