// Synthetic bundle-adjustment scenes with known truth, for the BA tests and the background
// global BA's: cameras on an arc or a line, points projected with Gaussian noise and optional
// gross outliers, the map built from them with chosen keyframes and points perturbed, and the
// errors after the similarity that best maps an estimate onto the truth (the monocular gauge).
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <random>
#include <set>
#include <vector>

#include "core/map/map.hpp"
#include "mapping/test_camera.hpp"

namespace qdslam::ba_test {

inline CameraIntrinsics intrinsics() { return test::test_intrinsics(); }

using test::look_at;

struct Scene {
  std::vector<SE3d> T_w_c;              // truth
  std::vector<Eigen::Vector3d> points;  // truth
  std::vector<FrameDataPtr> frames;
  // per camera: (point index, keypoint index) of every projected point
  std::vector<std::vector<std::pair<int, int>>> seen;
  std::set<std::pair<int, int>> gross;  // (camera, point) observations made gross outliers
  std::vector<int> clutter;             // per camera: index of the first unmatched clutter keypoint
};

// Projects every point into every camera (noise_px Gaussian; `gross_ratio` of the observations moved
// 15-40 px); each frame also gets 10 clutter keypoints at random pixels.
inline Scene make_scene(std::vector<SE3d> cams, std::vector<Eigen::Vector3d> points, double noise_px,
                        double gross_ratio, unsigned seed) {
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
inline Scene arc_scene(int n_points, double noise_px, double gross_ratio, unsigned seed) {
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
inline Scene strip_scene(int n_points, double noise_px, unsigned seed) {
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

inline SE3d perturb(const SE3d& T, std::mt19937& rng, double rot, double trans) {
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
inline void build_map(Built& b, const Scene& s, const std::set<int>& perturbed, bool perturb_all_points,
                      unsigned seed) {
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
    const Eigen::Vector3d d =
        move ? Eigen::Vector3d(0.03 * g(rng), 0.03 * g(rng), 0.03 * g(rng)) : Eigen::Vector3d::Zero();
    const LandmarkId l = b.map.add_landmark(s.points[i] + d, static_cast<KeyframeId>(by_point[i][0].first));
    for (const auto& [c, kp] : by_point[i]) b.map.add_observation(l, static_cast<KeyframeId>(c), kp);
    b.map.update_landmark_appearance(l);
    b.lm_of_point[i] = l;
  }
  for (std::size_t c = 0; c < s.T_w_c.size(); ++c) b.map.update_covisibility(static_cast<KeyframeId>(c));
}

inline double rotation_error(const SE3d& a, const SE3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

struct Errors {
  double max_centre = 0, max_rotation = 0, median_point = 0;
};

// Errors after the similarity that best maps the estimate onto the truth (monocular gauge).
inline Errors aligned_errors(const Built& b, const Scene& s) {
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

}  // namespace qdslam::ba_test
