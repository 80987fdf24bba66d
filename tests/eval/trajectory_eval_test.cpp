// Trajectory evaluation: known Sim3, known noise, SE3 mode, association, RPE, error cases.
#include "core/eval/trajectory_eval.hpp"

#include <gtest/gtest.h>

#include <random>

#include "core/base/error.hpp"
#include "test_shapes.hpp"

namespace qdslam {
namespace {

// A 3D curve with turning orientation, 30 Hz.
Trajectory ground_truth(std::size_t n, double t0 = 100.0) {
  Trajectory traj;
  for (std::size_t i = 0; i < n; ++i) {
    const double u = 0.05 * static_cast<double>(i);
    StampedPose p;
    p.timestamp = t0 + static_cast<double>(i) / 30.0;
    p.T_w_c.linear() = (Eigen::AngleAxisd(0.3 * u, Eigen::Vector3d::UnitZ()) *
                        Eigen::AngleAxisd(0.2 * std::sin(u), Eigen::Vector3d::UnitX()))
                           .toRotationMatrix();
    p.T_w_c.translation() =
        Eigen::Vector3d(3.0 * std::cos(0.4 * u), 2.0 * std::sin(0.5 * u), 0.1 * u + 0.5 * std::sin(u));
    traj.push_back(p);
  }
  return traj;
}

// The estimate in its own frame: est = S⁻¹ applied to GT, so the alignment must find S.
Trajectory moved(const Trajectory& gt, const Sim3& S) {
  const Sim3 inv = S.inverse();
  Trajectory est = gt;
  for (auto& p : est) p.T_w_c = inv.apply(p.T_w_c);
  return est;
}

TEST(TrajectoryEval, RecoversKnownSim3) {
  const Trajectory gt = ground_truth(300);
  const Sim3 S = test::make_sim3(2.5, {0.2, 0.9, -0.3}, 0.8, {1.5, -4.0, 2.0});
  const TrajectoryEvalResult r = evaluate_trajectory(moved(gt, S), gt);
  EXPECT_EQ(r.matched, 300u);
  EXPECT_LT(r.ate.rmse, 1e-9);
  EXPECT_LT(r.ate.max, 1e-9);
  EXPECT_NEAR(r.alignment.s, 2.5, 1e-6);
  EXPECT_LT((r.alignment.R - S.R).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT((r.alignment.t - S.t).cwiseAbs().maxCoeff(), 1e-6);
  ASSERT_TRUE(r.rpe.has_value());
  EXPECT_LT(r.rpe->translation.rmse, 1e-9);
  EXPECT_LT(r.rpe->rotation_deg.rmse, 1e-6);
  EXPECT_GT(r.gt_path_length, 5.0);
}

TEST(TrajectoryEval, NoiseGivesExpectedAteStatistics) {
  const Trajectory gt = ground_truth(3000);
  const double sigma = 0.01;
  Trajectory est = moved(gt, test::make_sim3(0.5, {1, 0, 0}, 0.3, {0, 1, 0}));
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, sigma / 0.5);  // the estimate's frame is 1/0.5 larger
  for (auto& p : est) p.T_w_c.translation() += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  const TrajectoryEvalResult r = evaluate_trajectory(est, gt);
  // |e| of isotropic 3D Gaussian noise: E|e|² = 3σ², E|e| = 2σ·sqrt(2/π), median ≈ 1.538σ; the
  // 7-parameter fit absorbs a negligible 7/3000 of the variance.
  EXPECT_NEAR(r.ate.rmse, std::sqrt(3.0) * sigma, 0.03 * std::sqrt(3.0) * sigma);
  EXPECT_NEAR(r.ate.mean, 2.0 * sigma * std::sqrt(2.0 / M_PI), 0.03 * sigma * 1.6);
  EXPECT_NEAR(r.ate.median, 1.538 * sigma, 0.05 * 1.538 * sigma);
  EXPECT_NEAR(r.alignment.s, 0.5, 1e-3);
  EXPECT_NEAR(r.ate_rmse_percent, 100.0 * r.ate.rmse / r.gt_path_length, 1e-12);
}

TEST(TrajectoryEval, Se3ModeOnRigidMotion) {
  const Trajectory gt = ground_truth(200);
  const Sim3 S = test::make_sim3(1.0, {1, 1, 1}, -0.7, {10, 0, -3});
  TrajectoryEvalOptions o;
  o.alignment = TrajectoryAlignment::kSE3;
  const TrajectoryEvalResult r = evaluate_trajectory(moved(gt, S), gt, o);
  EXPECT_LT(r.ate.rmse, 1e-9);
  EXPECT_EQ(r.alignment.s, 1.0);
  EXPECT_LT((r.alignment.R - S.R).cwiseAbs().maxCoeff(), 1e-6);
  // SE3 cannot absorb a scale: a 2x estimate leaves a large error.
  const TrajectoryEvalResult scaled =
      evaluate_trajectory(moved(gt, test::make_sim3(2.0, {1, 0, 0}, 0.0, {0, 0, 0})), gt, o);
  EXPECT_GT(scaled.ate.rmse, 0.1);
}

TEST(TrajectoryEval, AssociationWithOffsetsAndMissingPoses) {
  const Trajectory gt = ground_truth(100);
  Trajectory est;
  for (std::size_t i = 0; i < gt.size(); ++i) {
    if (i % 10 == 3) continue;  // 10 estimates missing
    StampedPose p = gt[i];
    p.timestamp += (i % 2 == 0) ? 0.008 : -0.012;
    est.push_back(p);
  }
  StampedPose far = gt.back();
  far.timestamp += 1.0;  // no GT near it
  est.push_back(far);
  const auto pairs = associate_timestamps(est, gt, 0.02);
  ASSERT_EQ(pairs.size(), 90u);
  for (const auto& pr : pairs) EXPECT_NEAR(est[pr.est].timestamp, gt[pr.gt].timestamp, 0.0121);
  for (const auto& pr : pairs) EXPECT_EQ(est[pr.est].T_w_c.translation(), gt[pr.gt].T_w_c.translation());
  const TrajectoryEvalResult r = evaluate_trajectory(est, gt);
  EXPECT_EQ(r.matched, 90u);
  EXPECT_EQ(r.est_poses, 91u);
  EXPECT_LT(r.ate.rmse, 1e-9);
  EXPECT_TRUE(associate_timestamps(est, gt, 0.005).empty());
}

TEST(TrajectoryEval, AssociationIsOneToOneAndPrefersTheCloser) {
  Trajectory gt(3), est(3);
  gt[0].timestamp = 1.0;
  gt[1].timestamp = 2.0;
  gt[2].timestamp = 3.0;
  est[0].timestamp = 1.996;  // both near GT 2.0; the closer one (2.003 is farther) wins
  est[1].timestamp = 2.003;
  est[2].timestamp = 3.001;
  const auto pairs = associate_timestamps(est, gt, 0.02);
  ASSERT_EQ(pairs.size(), 2u);
  EXPECT_EQ(pairs[0].est, 1u);
  EXPECT_EQ(pairs[0].gt, 1u);
  EXPECT_EQ(pairs[1].est, 2u);
  EXPECT_EQ(pairs[1].gt, 2u);
}

TEST(TrajectoryEval, RpeOfConstantPerStepError) {
  const Trajectory gt = ground_truth(120);
  SE3d E = SE3d::Identity();
  E.linear() = Eigen::AngleAxisd(0.5 * M_PI / 180.0, Eigen::Vector3d(0.3, 1, 0).normalized()).toRotationMatrix();
  E.translation() = Eigen::Vector3d(0.01, 0.0, 0.0);
  Trajectory est = gt;
  for (std::size_t i = 1; i < gt.size(); ++i)
    est[i].T_w_c = est[i - 1].T_w_c * (gt[i - 1].T_w_c.inverse() * gt[i].T_w_c) * E;
  TrajectoryEvalOptions o;
  o.alignment = TrajectoryAlignment::kSE3;
  const TrajectoryEvalResult r = evaluate_trajectory(est, gt, o);
  ASSERT_TRUE(r.rpe.has_value());
  EXPECT_EQ(r.rpe->translation.count, 119u);
  EXPECT_NEAR(r.rpe->translation.rmse, 0.01, 1e-9);
  EXPECT_NEAR(r.rpe->translation.max, 0.01, 1e-9);
  EXPECT_NEAR(r.rpe->translation.min, 0.01, 1e-9);
  EXPECT_NEAR(r.rpe->rotation_deg.rmse, 0.5, 1e-7);
  EXPECT_NEAR(r.rpe->rotation_deg.min, 0.5, 1e-7);
}

TEST(TrajectoryEval, RpeTimeDeltaMatchesFrameDelta) {
  const Trajectory gt = ground_truth(90);
  Trajectory est = gt;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.01);
  for (auto& p : est) p.T_w_c.translation() += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  TrajectoryEvalOptions frames;
  frames.rpe_delta_frames = 3;
  TrajectoryEvalOptions seconds;
  seconds.rpe_delta_seconds = 0.1;  // 3 frames at 30 Hz
  const auto a = evaluate_trajectory(est, gt, frames);
  const auto b = evaluate_trajectory(est, gt, seconds);
  ASSERT_TRUE(a.rpe && b.rpe);
  EXPECT_EQ(a.rpe->translation.count, 87u);
  EXPECT_EQ(b.rpe->translation.count, 87u);
  EXPECT_DOUBLE_EQ(a.rpe->translation.rmse, b.rpe->translation.rmse);
  EXPECT_DOUBLE_EQ(a.rpe->rotation_deg.rmse, b.rpe->rotation_deg.rmse);
  EXPECT_GT(a.rpe->translation.rmse, 0.005);
  EXPECT_EQ(b.rpe->delta, "0.1 s");
}

TEST(TrajectoryEval, RpeScalesEstimateTranslations) {
  const Trajectory gt = ground_truth(60);
  const TrajectoryEvalResult r = evaluate_trajectory(moved(gt, test::make_sim3(4.0, {0, 0, 1}, 0.0, {0, 0, 0})), gt);
  ASSERT_TRUE(r.rpe.has_value());
  EXPECT_LT(r.rpe->translation.rmse, 1e-9);
}

TEST(TrajectoryEval, PathLengthAndPercent) {
  Trajectory gt(5);
  for (std::size_t i = 0; i < 5; ++i) {
    gt[i].timestamp = static_cast<double>(i);
    gt[i].T_w_c.translation() = Eigen::Vector3d(static_cast<double>(i), (i % 2) * 1.0, (i / 2) * 0.5);
  }
  Trajectory est(gt.begin() + 1, gt.end());  // matched span: GT poses 1..4
  const TrajectoryEvalResult r = evaluate_trajectory(est, gt);
  double expected = 0.0;
  for (std::size_t i = 1; i < 4; ++i) expected += (gt[i + 1].T_w_c.translation() - gt[i].T_w_c.translation()).norm();
  EXPECT_NEAR(r.gt_path_length, expected, 1e-12);
  EXPECT_EQ(r.matched, 4u);
}

TEST(TrajectoryEval, ErrorsAreTyped) {
  const Trajectory gt = ground_truth(50);
  EXPECT_THROW(evaluate_trajectory(Trajectory(gt.begin(), gt.begin() + 2), gt), InputError);
  Trajectory shifted = gt;
  for (auto& p : shifted) p.timestamp += 5.0;
  try {
    evaluate_trajectory(shifted, gt);
    ADD_FAILURE() << "no error for disjoint time ranges";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("only 0 of 50"), std::string::npos) << e.what();
  }
  Trajectory line = gt;
  for (std::size_t i = 0; i < line.size(); ++i) line[i].T_w_c.translation() = Eigen::Vector3d(1.0 * i, 2.0 * i, 0.0);
  EXPECT_THROW(evaluate_trajectory(line, line), InputError);
  Trajectory unsorted = gt;
  std::swap(unsorted[3], unsorted[4]);
  EXPECT_THROW(evaluate_trajectory(unsorted, gt), InputError);
  TrajectoryEvalOptions bad;
  bad.max_dt = 0.0;
  EXPECT_THROW(evaluate_trajectory(gt, gt, bad), ConfigError);
  bad = {};
  bad.rpe_delta_frames = 0;
  EXPECT_THROW(evaluate_trajectory(gt, gt, bad), ConfigError);
  EXPECT_THROW(parse_trajectory_alignment("sim2"), ConfigError);
  EXPECT_EQ(parse_trajectory_alignment("se3"), TrajectoryAlignment::kSE3);
}

TEST(TrajectoryEval, JsonCarriesTheSummary) {
  const Trajectory gt = ground_truth(40);
  const nlohmann::json j = evaluate_trajectory(gt, gt);
  EXPECT_EQ(j.at("matched").get<int>(), 40);
  EXPECT_EQ(j.at("options").at("alignment").get<std::string>(), "sim3");
  EXPECT_TRUE(j.at("ate").contains("rmse"));
  EXPECT_TRUE(j.at("rpe").at("rotation_deg").contains("median"));
  EXPECT_NEAR(j.at("alignment").at("scale").get<double>(), 1.0, 1e-9);
  const Trajectory few(gt.begin(), gt.begin() + 3);
  TrajectoryEvalOptions o;
  o.rpe_delta_frames = 5;
  const nlohmann::json k = evaluate_trajectory(few, gt, o);
  EXPECT_TRUE(k.at("rpe").is_null());
}

}  // namespace
}  // namespace qdslam
