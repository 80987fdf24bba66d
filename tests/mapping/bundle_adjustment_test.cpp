// Bundle adjustment on synthetic scenes with known truth: analytic Jacobians, convergence to the
// noise level, outlier pruning, the local window / fixed split, the gauge, the stop flag,
// degenerate input and determinism.
#include "core/mapping/bundle_adjustment.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <random>
#include <set>

#include "core/mapping/schur_solver.hpp"
#include "mapping/ba_test_scene.hpp"

namespace qdslam {
namespace {

using namespace ba_test;

TEST(BundleAdjustmentJacobian, AnalyticMatchesCentralDifferences) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 20; ++k) {
    // Half the samples near the identity rotation, to cover the small-angle branch.
    const double scale = k % 2 ? 1.0 : 1e-5;
    double pose[6] = {scale * u(rng), scale * u(rng), scale * u(rng), u(rng), u(rng), 4 + u(rng)};
    double point[3] = {u(rng), u(rng), 2 + u(rng)};
    const double xn_x = 0.1 * u(rng), xn_y = 0.1 * u(rng), sigma = 1.2;
    double r[2], Jp[12], Jl[6];
    ASSERT_TRUE(detail::ba_residual(pose, point, xn_x, xn_y, 500, 480, sigma, r, Jp, Jl));
    const double h = 1e-6;
    auto numeric = [&](double* param, int j, double* out) {
      const double keep = param[j];
      double rp[2], rm[2];
      param[j] = keep + h;
      detail::ba_residual(pose, point, xn_x, xn_y, 500, 480, sigma, rp, nullptr, nullptr);
      param[j] = keep - h;
      detail::ba_residual(pose, point, xn_x, xn_y, 500, 480, sigma, rm, nullptr, nullptr);
      param[j] = keep;
      out[0] = (rp[0] - rm[0]) / (2 * h);
      out[1] = (rp[1] - rm[1]) / (2 * h);
    };
    for (int j = 0; j < 6; ++j) {
      double d[2];
      numeric(pose, j, d);
      EXPECT_NEAR(Jp[j], d[0], 1e-5 * (1 + std::abs(d[0]))) << "pose col " << j << " sample " << k;
      EXPECT_NEAR(Jp[6 + j], d[1], 1e-5 * (1 + std::abs(d[1]))) << "pose col " << j << " sample " << k;
    }
    for (int j = 0; j < 3; ++j) {
      double d[2];
      numeric(point, j, d);
      EXPECT_NEAR(Jl[j], d[0], 1e-5 * (1 + std::abs(d[0]))) << "point col " << j;
      EXPECT_NEAR(Jl[3 + j], d[1], 1e-5 * (1 + std::abs(d[1]))) << "point col " << j;
    }
  }
  double pose[6] = {0, 0, 0, 0, 0, -5}, point[3] = {0, 0, 1}, r[2];
  EXPECT_FALSE(detail::ba_residual(pose, point, 0, 0, 500, 500, 1, r, nullptr, nullptr));  // behind
}

TEST(BundleAdjustment, GlobalRecoversPerturbedSceneToNoiseLevel) {
  const Scene s = arc_scene(400, 0.5, 0.0, 11);
  Built b;
  build_map(b, s, {1, 2, 3, 4, 5}, true, 12);
  const Errors before = aligned_errors(b, s);
  const SE3d first = b.map.keyframe(0)->T_w_c;
  BundleAdjustmentOptions opt;
  opt.iterations = 20;
  const BundleAdjustmentReport rep = global_bundle_adjustment(b.map, PinholeCamera(intrinsics()), opt);
  ASSERT_TRUE(rep.ok) << rep.message;
  EXPECT_EQ(rep.keyframes_fixed, 1);
  EXPECT_EQ(rep.keyframes_optimised, 5);
  EXPECT_GT(rep.initial_rms_px, 2.0);
  // 0.5 px per axis is 0.71 px per 2D error; the fit absorbs a little of it.
  EXPECT_LT(rep.final_rms_px, 0.75);
  EXPECT_GT(rep.final_rms_px, 0.5);
  EXPECT_TRUE(b.map.keyframe(0)->T_w_c.isApprox(first, 0.0));  // the gauge keyframe did not move
  const Errors after = aligned_errors(b, s);
  // Noise-limited: the same minimum is reached from any start near the truth.
  EXPECT_LT(after.max_centre, 0.02);
  EXPECT_LT(after.max_rotation, 3e-3);
  EXPECT_LT(after.median_point, 0.02);
  EXPECT_LT(after.median_point, 0.3 * before.median_point);
  EXPECT_LT(after.max_centre, 0.3 * before.max_centre);
  EXPECT_LT(rep.outliers_removed, 4);  // Gaussian 0.5 px noise essentially never exceeds chi2 5.991
}

TEST(BundleAdjustment, RemovesGrossOutliersFromTheMap) {
  Scene s = arc_scene(400, 0.5, 0.04, 21);
  Built b;
  build_map(b, s, {1, 2, 3, 4, 5}, true, 22);
  // A landmark left with two observations, one of them relinked to a clutter keypoint (a wrong
  // association): after pruning it has a single observation and must disappear.
  LandmarkId victim = kNoId;
  for (std::size_t i = 0; i < s.points.size() && victim == kNoId; ++i) {
    const LandmarkId l = b.lm_of_point[i];
    if (l == kNoId || b.map.landmark(l)->observations.size() < 3) continue;
    bool clean = true;
    for (const auto& [kf, kp] : b.map.landmark(l)->observations)
      clean = clean && !s.gross.count({static_cast<int>(kf), static_cast<int>(i)});
    if (clean) victim = l;
  }
  ASSERT_NE(victim, kNoId);
  std::vector<KeyframeId> kfs;
  for (const auto& [kf, kp] : b.map.landmark(victim)->observations) kfs.push_back(kf);
  for (std::size_t j = 2; j < kfs.size(); ++j) b.map.erase_observation(victim, kfs[j]);
  b.map.add_observation(victim, kfs[1], s.clutter[kfs[1]] + 3);

  const BundleAdjustmentReport rep = global_bundle_adjustment(b.map, PinholeCamera(intrinsics()));
  ASSERT_TRUE(rep.ok) << rep.message;
  EXPECT_EQ(b.map.landmark(victim), nullptr);
  int gross_left = 0, good_lost = 0, good_total = 0;
  for (std::size_t c = 0; c < s.seen.size(); ++c) {
    for (const auto& [pt, kp] : s.seen[c]) {
      const LandmarkId l = b.lm_of_point[static_cast<std::size_t>(pt)];
      if (l == kNoId || l == victim) continue;
      const Landmark* lm = b.map.landmark(l);
      const bool linked = lm && lm->observations.count(static_cast<KeyframeId>(c));
      if (s.gross.count({static_cast<int>(c), pt})) {
        gross_left += linked ? 1 : 0;
      } else {
        ++good_total;
        good_lost += linked ? 0 : 1;
      }
    }
  }
  EXPECT_EQ(gross_left, 0);
  EXPECT_LT(good_lost, 0.01 * good_total);
  EXPECT_GE(rep.outliers_removed, static_cast<int>(s.gross.size()) / 2);
  for (const auto& [id, lm] : b.map.landmarks()) EXPECT_GE(lm.observations.size(), 2u) << id;
  EXPECT_LT(rep.final_rms_px, 0.8);
}

// The strip's far end is weakly constrained (rotation and sideways translation trade off), so with
// noise the estimate settles a few mm / mrad off the truth; noise-free it must be exact.
void check_local_window(double noise_px, double tol_t, double tol_r, double max_rms) {
  SCOPED_TRACE(noise_px);
  const Scene s = strip_scene(1000, noise_px, 31);
  Built probe;
  build_map(probe, s, {}, false, 32);
  std::vector<KeyframeId> local = probe.map.covisible(9);
  local.push_back(9);
  std::set<int> local_set;
  for (KeyframeId k : local) local_set.insert(static_cast<int>(k));
  ASSERT_LT(local_set.size(), 8u);  // the window is a strict subset: the layout works as intended

  Built b;
  build_map(b, s, local_set, false, 32);
  std::vector<SE3d> before;
  for (int c = 0; c < 10; ++c) before.push_back(b.map.keyframe(static_cast<KeyframeId>(c))->T_w_c);
  std::map<LandmarkId, Eigen::Vector3d> outside;  // landmarks not seen by the window
  for (const auto& [id, lm] : b.map.landmarks()) {
    bool seen = false;
    for (const auto& [kf, kp] : lm.observations) seen = seen || local_set.count(static_cast<int>(kf));
    if (!seen) outside[id] = lm.p_w;
  }
  ASSERT_FALSE(outside.empty());

  BundleAdjustmentOptions opt;
  opt.iterations = 20;
  const BundleAdjustmentReport rep = local_bundle_adjustment(b.map, 9, PinholeCamera(intrinsics()), opt);
  ASSERT_TRUE(rep.ok) << rep.message;
  EXPECT_EQ(rep.keyframes_optimised, static_cast<int>(local_set.size()));
  EXPECT_GE(rep.keyframes_fixed, 1);
  EXPECT_GT(rep.initial_rms_px, 5.0);
  EXPECT_LT(rep.final_rms_px, max_rms);
  for (int c = 0; c < 10; ++c) {
    const SE3d& T = b.map.keyframe(static_cast<KeyframeId>(c))->T_w_c;
    const SE3d& truth = s.T_w_c[static_cast<std::size_t>(c)];
    if (local_set.count(c)) {
      // The fixed keyframes sit at the truth, so the gauge (scale included) is the true one.
      EXPECT_LT((T.translation() - truth.translation()).norm(), tol_t) << c;
      EXPECT_LT(rotation_error(T, truth), tol_r) << c;
      EXPECT_LT(rotation_error(T, truth), 0.3 * rotation_error(before[static_cast<std::size_t>(c)], truth)) << c;
    } else {
      EXPECT_TRUE(T.isApprox(before[static_cast<std::size_t>(c)], 0.0)) << "non-local keyframe " << c << " moved";
    }
  }
  for (const auto& [id, p] : outside) {
    ASSERT_NE(b.map.landmark(id), nullptr);
    EXPECT_TRUE(b.map.landmark(id)->p_w == p) << id;
  }
}

TEST(BundleAdjustment, LocalWindowMovesOnlyLocalKeyframes) {
  check_local_window(0.0, 1e-6, 1e-7, 1e-5);
  check_local_window(0.3, 0.02, 3e-3, 0.5);
}

TEST(BundleAdjustment, YoungMapHoldsOldestLocalKeyframe) {
  const Scene s = arc_scene(300, 0.3, 0.0, 41);
  Built b;
  build_map(b, s, {1, 2, 3, 4, 5}, true, 42);  // every keyframe covisible with every other
  const SE3d oldest = b.map.keyframe(0)->T_w_c;
  const BundleAdjustmentReport rep = local_bundle_adjustment(b.map, 3, PinholeCamera(intrinsics()));
  ASSERT_TRUE(rep.ok) << rep.message;
  EXPECT_EQ(rep.keyframes_fixed, 1);
  EXPECT_EQ(rep.keyframes_optimised, 5);
  EXPECT_TRUE(b.map.keyframe(0)->T_w_c.isApprox(oldest, 0.0));
  EXPECT_LT(rep.final_rms_px, rep.initial_rms_px);
}

TEST(BundleAdjustment, StopFlagSetBeforehandReturnsAtOnceLeavingTheMap) {
  const Scene s = arc_scene(200, 0.5, 0.0, 51);
  Built b;
  build_map(b, s, {1, 2, 3, 4, 5}, true, 52);
  std::vector<SE3d> poses;
  for (const auto& [id, kf] : b.map.keyframes()) poses.push_back(kf.T_w_c);
  const std::size_t n_landmarks = b.map.landmark_count();
  const std::atomic<bool> stop{true};
  const BundleAdjustmentReport rep = local_bundle_adjustment(b.map, 2, PinholeCamera(intrinsics()), {}, &stop);
  EXPECT_TRUE(rep.ok);
  EXPECT_EQ(rep.observations, 0);
  std::size_t i = 0;
  for (const auto& [id, kf] : b.map.keyframes()) EXPECT_TRUE(kf.T_w_c.isApprox(poses[i++], 0.0));
  EXPECT_EQ(b.map.landmark_count(), n_landmarks);

  // A flag that stays false changes nothing about the result.
  Built c;
  build_map(c, s, {1, 2, 3, 4, 5}, true, 52);
  const std::atomic<bool> go{false};
  const BundleAdjustmentReport with_flag = local_bundle_adjustment(c.map, 2, PinholeCamera(intrinsics()), {}, &go);
  Built d;
  build_map(d, s, {1, 2, 3, 4, 5}, true, 52);
  const BundleAdjustmentReport without = local_bundle_adjustment(d.map, 2, PinholeCamera(intrinsics()));
  EXPECT_TRUE(with_flag.ok && without.ok);
  EXPECT_EQ(with_flag.final_rms_px, without.final_rms_px);
}

TEST(BundleAdjustment, DegenerateInputIsReportedNotThrown) {
  const PinholeCamera cam(intrinsics());
  Map empty;
  BundleAdjustmentReport rep;
  EXPECT_NO_THROW(rep = global_bundle_adjustment(empty, cam));
  EXPECT_FALSE(rep.ok);
  EXPECT_FALSE(rep.message.empty());

  EXPECT_NO_THROW(rep = local_bundle_adjustment(empty, 7, cam));
  EXPECT_FALSE(rep.ok);
  EXPECT_NE(rep.message.find("7"), std::string::npos);

  const Scene s = arc_scene(50, 0.5, 0.0, 61);
  Map lonely;
  const KeyframeId k = lonely.add_keyframe(s.frames[0], s.T_w_c[0]);
  EXPECT_NO_THROW(rep = local_bundle_adjustment(lonely, k, cam));
  EXPECT_FALSE(rep.ok);
  EXPECT_FALSE(rep.message.empty());

  Built ok_scene;
  build_map(ok_scene, arc_scene(100, 0.5, 0.0, 62), {1, 2}, true, 63);
  BundleAdjustmentOptions bad;
  bad.huber_chi2 = -1;
  EXPECT_NO_THROW(rep = global_bundle_adjustment(ok_scene.map, cam, bad));
  EXPECT_FALSE(rep.ok);
  EXPECT_NE(rep.message.find("huber_chi2"), std::string::npos);

  // Landmarks whose every observation is behind its camera leave nothing to optimise.
  Map behind;
  const KeyframeId k0 = behind.add_keyframe(s.frames[0], s.T_w_c[0]);
  const KeyframeId k1 = behind.add_keyframe(s.frames[1], s.T_w_c[1]);
  const LandmarkId l = behind.add_landmark(s.T_w_c[0] * Eigen::Vector3d(0, 0, -50), k0);
  behind.add_observation(l, k0, 0);
  behind.add_observation(l, k1, 0);
  EXPECT_NO_THROW(rep = global_bundle_adjustment(behind, cam));
  EXPECT_FALSE(rep.ok);
}

TEST(BundleAdjustment, IsDeterministic) {
  const Scene s = arc_scene(300, 0.8, 0.03, 71);
  Built a, b;
  build_map(a, s, {1, 2, 3, 4, 5}, true, 72);
  build_map(b, s, {1, 2, 3, 4, 5}, true, 72);
  const BundleAdjustmentReport ra = local_bundle_adjustment(a.map, 4, PinholeCamera(intrinsics()));
  const BundleAdjustmentReport rb = local_bundle_adjustment(b.map, 4, PinholeCamera(intrinsics()));
  ASSERT_TRUE(ra.ok && rb.ok);
  EXPECT_EQ(ra.final_rms_px, rb.final_rms_px);
  EXPECT_EQ(ra.outliers_removed, rb.outliers_removed);
  for (const auto& [id, kf] : a.map.keyframes()) EXPECT_TRUE(kf.T_w_c.matrix() == b.map.keyframe(id)->T_w_c.matrix());
  for (const auto& [id, lm] : a.map.landmarks()) {
    ASSERT_NE(b.map.landmark(id), nullptr);
    EXPECT_TRUE(lm.p_w == b.map.landmark(id)->p_w);
  }
}

// One solver thread evaluates each pose's rotation once per evaluation (a per-pose cache); more
// threads compute it per residual. A stale cached rotation or Jacobian would send the two
// optimisations apart; the same steps agree up to the threaded solver's summation order.
TEST(BundleAdjustment, CachedRotationsGiveTheSameOptimisationAsPerResidualOnes) {
  const Scene s = arc_scene(300, 0.8, 0.03, 81);
  Built a, b;
  build_map(a, s, {1, 2, 3, 4, 5}, true, 82);
  build_map(b, s, {1, 2, 3, 4, 5}, true, 82);
  BundleAdjustmentOptions one, two;  // the rotation cache is the Ceres path's
  one.solver = two.solver = BaSolver::kCeres;
  one.num_threads = 1;
  two.num_threads = 2;
  const BundleAdjustmentReport ra = local_bundle_adjustment(a.map, 4, PinholeCamera(intrinsics()), one);
  const BundleAdjustmentReport rb = local_bundle_adjustment(b.map, 4, PinholeCamera(intrinsics()), two);
  ASSERT_TRUE(ra.ok && rb.ok);
  ASSERT_GT(ra.initial_rms_px, 2.0 * ra.final_rms_px);  // the optimisation moved the window
  EXPECT_NEAR(ra.final_rms_px, rb.final_rms_px, 1e-9);
  EXPECT_EQ(ra.outliers_removed, rb.outliers_removed);
  for (const auto& [id, kf] : a.map.keyframes())
    EXPECT_LT((kf.T_w_c.matrix() - b.map.keyframe(id)->T_w_c.matrix()).cwiseAbs().maxCoeff(), 1e-9) << id;
  for (const auto& [id, lm] : a.map.landmarks()) {
    ASSERT_NE(b.map.landmark(id), nullptr);
    EXPECT_LT((lm.p_w - b.map.landmark(id)->p_w).norm(), 1e-9) << id;
  }
}

// Our solver replaces Ceres for local windows: on the same window (noise and gross outliers) it
// must reach Ceres' minimum, not merely lower the error.
TEST(BundleAdjustment, SchurSolverReachesTheMinimumCeresReaches) {
  const Scene s = arc_scene(300, 0.8, 0.03, 91);
  Built a, b;
  build_map(a, s, {1, 2, 3, 4, 5}, true, 92);
  build_map(b, s, {1, 2, 3, 4, 5}, true, 92);
  BundleAdjustmentOptions ours, ceres;
  ours.iterations = ceres.iterations = 30;
  ceres.solver = BaSolver::kCeres;
  const BundleAdjustmentReport ra = local_bundle_adjustment(a.map, 4, PinholeCamera(intrinsics()), ours);
  const BundleAdjustmentReport rb = local_bundle_adjustment(b.map, 4, PinholeCamera(intrinsics()), ceres);
  ASSERT_TRUE(ra.ok) << ra.message;
  ASSERT_TRUE(rb.ok) << rb.message;
  EXPECT_NE(ra.message.find("Schur LM"), std::string::npos) << ra.message;
  EXPECT_NE(rb.message.find("Ceres"), std::string::npos) << rb.message;
  ASSERT_GT(ra.initial_rms_px, 2.0 * ra.final_rms_px);
  EXPECT_NEAR(ra.final_rms_px, rb.final_rms_px, 1e-3 * rb.final_rms_px);
  EXPECT_EQ(ra.outliers_removed, rb.outliers_removed);
  for (const auto& [id, kf] : a.map.keyframes()) {
    const SE3d& other = b.map.keyframe(id)->T_w_c;
    EXPECT_LT((kf.center() - other.translation()).norm(), 1e-4) << id;
    EXPECT_LT(rotation_error(kf.T_w_c, other), 1e-5) << id;
  }
}

// Noise-free observations of a perturbed two-camera scene: the solver must return to a zero cost,
// leave the constant pose alone, and refuse observations that are not grouped by point.
TEST(SchurSolver, ReachesZeroCostOnExactDataAndKeepsConstantPoses) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  detail::SchurProblem p;
  const Eigen::Matrix3d R1 = Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitY()).toRotationMatrix();
  p.R = {Eigen::Matrix3d::Identity(), R1, Eigen::AngleAxisd(-0.1, Eigen::Vector3d::UnitY()).toRotationMatrix()};
  p.t = {Eigen::Vector3d::Zero(), Eigen::Vector3d(-0.3, 0, 0), Eigen::Vector3d(0.3, 0.05, 0)};
  p.constant = {1, 1, 0};  // two constant cameras fix the gauge and the scale
  const std::vector<Eigen::Matrix3d> R_true = p.R;
  const std::vector<Eigen::Vector3d> t_true = p.t;
  std::vector<Eigen::Vector3d> truth;
  for (int j = 0; j < 60; ++j) truth.emplace_back(u(rng), u(rng), 4 + u(rng));
  for (std::uint32_t j = 0; j < truth.size(); ++j) {
    for (std::uint32_t c = 0; c < 3; ++c) {
      const Eigen::Vector3d pc = p.R[c] * truth[j] + p.t[c];
      p.observations.push_back({c, j, pc.hnormalized(), 500, 500});
    }
    p.points.push_back(truth[j] + 0.05 * Eigen::Vector3d(u(rng), u(rng), u(rng)));
  }
  p.R[2] = p.R[2] * Eigen::AngleAxisd(0.01, Eigen::Vector3d::UnitX()).toRotationMatrix();
  p.t[2] += Eigen::Vector3d(0.02, -0.01, 0.03);
  p.huber_delta = std::sqrt(5.991);
  const detail::SchurSummary sum = detail::solve_schur(p, 50);
  ASSERT_TRUE(sum.usable) << sum.message;
  EXPECT_TRUE(sum.converged) << sum.message;
  EXPECT_GT(sum.initial_cost, 100.0);
  EXPECT_LT(sum.final_cost, 1e-12);
  EXPECT_TRUE(p.R[0] == R_true[0] && p.t[0] == t_true[0]);
  EXPECT_TRUE(p.R[1] == R_true[1] && p.t[1] == t_true[1]);
  EXPECT_LT((p.t[2] - t_true[2]).norm(), 1e-8);
  EXPECT_LT((p.R[2] - R_true[2]).norm(), 1e-8);
  for (std::size_t j = 0; j < truth.size(); ++j) EXPECT_LT((p.points[j] - truth[j]).norm(), 1e-8) << j;

  detail::SchurProblem scattered = p;
  std::swap(scattered.observations[1], scattered.observations[3]);  // point 0, point 1, point 0
  const detail::SchurSummary bad = detail::solve_schur(scattered, 5);
  EXPECT_FALSE(bad.usable);
  EXPECT_NE(bad.message.find("not contiguous"), std::string::npos) << bad.message;
}

// The function tolerance (mapping.ba_function_tolerance for local BA) ends the iterations once a
// step lowers the cost by less than that fraction: a loose one stops sooner, near the same minimum.
TEST(SchurSolver, ALooserFunctionToleranceStopsSoonerNearTheSameCost) {
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> pixel(0.0, 1.0 / 500.0);  // one pixel at f = 500
  detail::SchurProblem p;
  for (int c = 0; c < 5; ++c) {
    p.R.push_back(Eigen::AngleAxisd(0.05 * c, Eigen::Vector3d::UnitY()).toRotationMatrix());
    p.t.emplace_back(-0.2 * c, 0.01 * c, 0);
    p.constant.push_back(c < 2 ? 1 : 0);
  }
  for (std::uint32_t j = 0; j < 200; ++j) {
    const Eigen::Vector3d X(u(rng), u(rng), 4 + u(rng));
    for (std::uint32_t c = 0; c < 5; ++c) {
      const Eigen::Vector2d xn = (p.R[c] * X + p.t[c]).hnormalized() + Eigen::Vector2d(pixel(rng), pixel(rng));
      p.observations.push_back({c, j, xn, 500, 500});
    }
    p.points.push_back(X + 0.05 * Eigen::Vector3d(u(rng), u(rng), u(rng)));
  }
  for (int c = 2; c < 5; ++c) p.t[static_cast<std::size_t>(c)] += Eigen::Vector3d(0.02, -0.01, 0.03);
  p.huber_delta = std::sqrt(5.991);
  detail::SchurProblem loose = p;
  const detail::SchurSummary tight_sum = detail::solve_schur(p, 50, nullptr, 1e-6);
  const detail::SchurSummary loose_sum = detail::solve_schur(loose, 50, nullptr, 1e-2);
  ASSERT_TRUE(tight_sum.usable && loose_sum.usable);
  EXPECT_EQ(loose_sum.message, "function tolerance reached");
  EXPECT_LT(loose_sum.iterations, tight_sum.iterations);
  EXPECT_GT(loose_sum.initial_cost, 10 * tight_sum.final_cost);
  EXPECT_LT(loose_sum.final_cost, 1.05 * tight_sum.final_cost);
}

}  // namespace
}  // namespace qdslam
