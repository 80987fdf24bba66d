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
#include "test_camera.hpp"

namespace qdslam {
namespace {

CameraIntrinsics intrinsics() { return test::test_intrinsics(); }

using test::look_at;

struct Scene {
  std::vector<SE3d> T_w_c;               // truth
  std::vector<Eigen::Vector3d> points;   // truth
  std::vector<FrameDataPtr> frames;
  // per camera: (point index, keypoint index) of every projected point
  std::vector<std::vector<std::pair<int, int>>> seen;
  std::set<std::pair<int, int>> gross;   // (camera, point) observations made gross outliers
  std::vector<int> clutter;              // per camera: index of the first unmatched clutter keypoint
};

// Projects every point into every camera (noise_px Gaussian; `gross_ratio` of the observations moved
// 15-40 px); each frame also gets 10 clutter keypoints at random pixels.
Scene make_scene(std::vector<SE3d> cams, std::vector<Eigen::Vector3d> points, double noise_px, double gross_ratio,
                 unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const CameraIntrinsics k = intrinsics();
  Scene s;
  s.T_w_c = std::move(cams);
  s.points = std::move(points);
  for (std::size_t c = 0; c < s.T_w_c.size(); ++c) {
    auto f = std::make_shared<FrameData>();
    f->width = k.width;
    f->height = k.height;
    f->level_scales = {1.0};
    std::vector<std::pair<int, int>> seen;
    auto add_keypoint = [&](double px, double py) {
      f->keypoints.emplace_back(cv::Point2f(static_cast<float>(px), static_cast<float>(py)), 31.0f, -1.0f, 1.0f, 0);
      f->normalized.emplace_back((px - k.cx) / k.fx, (py - k.cy) / k.fy);
      return static_cast<int>(f->keypoints.size()) - 1;
    };
    const SE3d T_c_w = s.T_w_c[c].inverse();
    for (std::size_t i = 0; i < s.points.size(); ++i) {
      const Eigen::Vector3d pc = T_c_w * s.points[i];
      if (pc.z() < 0.5) continue;
      double px = k.fx * pc.x() / pc.z() + k.cx, py = k.fy * pc.y() / pc.z() + k.cy;
      if (px < 0 || py < 0 || px > k.width - 1 || py > k.height - 1) continue;
      px += noise_px * g(rng);
      py += noise_px * g(rng);
      if (u(rng) < gross_ratio) {
        const double a = 2 * std::numbers::pi * u(rng), r = 15 + 25 * u(rng);
        px += r * std::cos(a);
        py += r * std::sin(a);
        s.gross.insert({static_cast<int>(c), static_cast<int>(i)});
      }
      seen.emplace_back(static_cast<int>(i), add_keypoint(px, py));
    }
    s.clutter.push_back(static_cast<int>(f->keypoints.size()));
    for (int j = 0; j < 10; ++j) add_keypoint(k.width * u(rng), k.height * u(rng));
    f->descriptors = cv::Mat(static_cast<int>(f->keypoints.size()), 32, CV_8U);
    for (int r = 0; r < f->descriptors.rows; ++r)
      for (int b = 0; b < 32; ++b) f->descriptors.at<std::uint8_t>(r, b) = static_cast<std::uint8_t>(rng() & 0xff);
    s.frames.push_back(f);
    s.seen.push_back(std::move(seen));
  }
  return s;
}

// Six cameras on a 0.7 rad arc of radius 6 looking at a 4 x 3 x 2 box of points.
Scene arc_scene(int n_points, double noise_px, double gross_ratio, unsigned seed) {
  const Eigen::Vector3d target(0, 0, 6);
  std::vector<SE3d> cams;
  for (int i = 0; i < 6; ++i) {
    const double a = -0.35 + 0.7 * i / 5.0;
    cams.push_back(look_at(target + 6.0 * Eigen::Vector3d(std::sin(a), 0.1 * std::sin(3 * a), -std::cos(a)), target));
  }
  std::mt19937 rng(seed + 1000);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < n_points; ++i) pts.emplace_back(2.0 * u(rng), 1.5 * u(rng), 6.0 + u(rng));
  return make_scene(cams, pts, noise_px, gross_ratio, seed);
}

// Ten cameras 1.5 apart on a line, looking along +z at a long strip of points: far-apart
// keyframes share nothing, so a local window is a strict subset of the map.
Scene strip_scene(int n_points, double noise_px, unsigned seed) {
  std::vector<SE3d> cams;
  for (int i = 0; i < 10; ++i) {
    const Eigen::Vector3d c(1.5 * i, 0.05 * std::sin(i), 0.0);
    cams.push_back(look_at(c, c + Eigen::Vector3d(0.02 * std::cos(i), 0, 1)));
  }
  std::mt19937 rng(seed + 1000);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < n_points; ++i) pts.emplace_back(-3.0 + 20.5 * u(rng), -1.2 + 2.4 * u(rng), 4.0 + u(rng));
  return make_scene(cams, pts, noise_px, 0.0, seed);
}

SE3d perturb(const SE3d& T, std::mt19937& rng, double rot, double trans) {
  std::normal_distribution<double> g(0.0, 1.0);
  const Eigen::Vector3d w(g(rng), g(rng), g(rng)), t(g(rng), g(rng), g(rng));
  SE3d out = T;
  out.linear() = Eigen::AngleAxisd(rot, w.normalized()).toRotationMatrix() * T.linear();
  out.translation() += trans * t.normalized();
  return out;
}

struct Built {
  Map map;
  std::vector<LandmarkId> lm_of_point;  // kNoId for points seen by fewer than two cameras
};

// Keyframe ids = camera indices. Cameras in `perturbed` get noisy poses; points seen by any of them
// (or all points when perturb_all_points) get noisy positions.
void build_map(Built& b, const Scene& s, const std::set<int>& perturbed, bool perturb_all_points, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  for (std::size_t c = 0; c < s.T_w_c.size(); ++c) {
    const bool p = perturbed.count(static_cast<int>(c)) > 0;
    b.map.add_keyframe(s.frames[c], p ? perturb(s.T_w_c[c], rng, 0.01, 0.08) : s.T_w_c[c]);
  }
  std::vector<std::vector<std::pair<int, int>>> by_point(s.points.size());
  for (std::size_t c = 0; c < s.seen.size(); ++c)
    for (const auto& [pt, kp] : s.seen[c]) by_point[static_cast<std::size_t>(pt)].emplace_back(static_cast<int>(c), kp);
  b.lm_of_point.assign(s.points.size(), kNoId);
  for (std::size_t i = 0; i < s.points.size(); ++i) {
    if (by_point[i].size() < 2) continue;
    bool move = perturb_all_points;
    for (const auto& [c, kp] : by_point[i]) move = move || perturbed.count(c) > 0;
    const Eigen::Vector3d d = move ? Eigen::Vector3d(0.03 * g(rng), 0.03 * g(rng), 0.03 * g(rng)) : Eigen::Vector3d::Zero();
    const LandmarkId l = b.map.add_landmark(s.points[i] + d,
                                            static_cast<KeyframeId>(by_point[i][0].first));
    for (const auto& [c, kp] : by_point[i]) b.map.add_observation(l, static_cast<KeyframeId>(c), kp);
    b.map.update_landmark_appearance(l);
    b.lm_of_point[i] = l;
  }
  for (std::size_t c = 0; c < s.T_w_c.size(); ++c) b.map.update_covisibility(static_cast<KeyframeId>(c));
}

double rotation_error(const SE3d& a, const SE3d& b) { return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle(); }

struct Errors {
  double max_centre = 0, max_rotation = 0, median_point = 0;
};

// Errors after the similarity that best maps the estimate onto the truth (monocular gauge).
Errors aligned_errors(const Built& b, const Scene& s) {
  std::vector<Eigen::Vector3d> est, truth;
  for (std::size_t c = 0; c < s.T_w_c.size(); ++c) {
    est.push_back(b.map.keyframe(static_cast<KeyframeId>(c))->center());
    truth.push_back(s.T_w_c[c].translation());
  }
  for (std::size_t i = 0; i < s.points.size(); ++i) {
    const Landmark* lm = b.lm_of_point[i] == kNoId ? nullptr : b.map.landmark(b.lm_of_point[i]);
    if (!lm) continue;
    est.push_back(lm->p_w);
    truth.push_back(s.points[i]);
  }
  Eigen::Matrix3Xd A(3, static_cast<long>(est.size())), B(3, static_cast<long>(est.size()));
  for (std::size_t i = 0; i < est.size(); ++i) {
    A.col(static_cast<long>(i)) = est[i];
    B.col(static_cast<long>(i)) = truth[i];
  }
  const Eigen::Matrix4d S = Eigen::umeyama(A, B, true);
  const Eigen::Matrix3d sR = S.topLeftCorner<3, 3>();
  const Eigen::Matrix3d R = sR / std::cbrt(sR.determinant());
  Errors e;
  std::vector<double> pe;
  for (std::size_t i = 0; i < est.size(); ++i) {
    const double d = (sR * est[i] + S.topRightCorner<3, 1>() - truth[i]).norm();
    if (i < s.T_w_c.size()) {
      e.max_centre = std::max(e.max_centre, d);
      SE3d aligned = SE3d::Identity();
      aligned.linear() = R * b.map.keyframe(static_cast<KeyframeId>(i))->T_w_c.linear();
      e.max_rotation = std::max(e.max_rotation, rotation_error(aligned, s.T_w_c[i]));
    } else {
      pe.push_back(d);
    }
  }
  std::nth_element(pe.begin(), pe.begin() + static_cast<long>(pe.size() / 2), pe.end());
  e.median_point = pe[pe.size() / 2];
  return e;
}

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

}  // namespace
}  // namespace qdslam
