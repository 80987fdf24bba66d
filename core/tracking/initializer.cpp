// Two-view initialisation (see initializer.hpp). OpenCV estimates H and F with RANSAC (its RNG is
// re-seeded on every call, so results are deterministic); scoring, model selection, pose
// disambiguation and triangulation checks are ours.
#include "core/tracking/initializer.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "core/geometry/triangulation.hpp"

namespace qdslam {
namespace {

constexpr double kChi2Homography = 5.991;  // 2 dof, 95%
constexpr double kChi2Fundamental = 3.841;  // 1 dof, 95%
constexpr double kScoreGamma = 5.991;       // same reward scale for both models
constexpr double kHomographyRatio = 0.45;   // choose H above this S_H / (S_H + S_F)
constexpr double kReprojChi2 = 4.0;         // px^2 (per sigma^2) for triangulated points
constexpr double kMinPointParallaxDeg = 0.25;

struct Candidate {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
};

double score_homography(const cv::Mat& H, const std::vector<cv::Point2d>& pr, const std::vector<cv::Point2d>& pc,
                        const std::vector<double>& sigma, std::vector<char>& inlier) {
  const cv::Mat H_inv = H.inv();
  const cv::Matx33d h(H), hi(H_inv);
  double score = 0;
  for (size_t i = 0; i < pr.size(); ++i) {
    const double s2 = sigma[i] * sigma[i];
    auto transfer = [](const cv::Matx33d& m, const cv::Point2d& p) {
      const cv::Vec3d q = m * cv::Vec3d(p.x, p.y, 1.0);
      return cv::Point2d(q[0] / q[2], q[1] / q[2]);
    };
    const cv::Point2d e1 = transfer(h, pr[i]) - pc[i], e2 = transfer(hi, pc[i]) - pr[i];
    const double d1 = e1.dot(e1) / s2, d2 = e2.dot(e2) / s2;
    inlier[i] = d1 < kChi2Homography && d2 < kChi2Homography;
    if (d1 < kChi2Homography) score += kScoreGamma - d1;
    if (d2 < kChi2Homography) score += kScoreGamma - d2;
  }
  return score;
}

double score_fundamental(const cv::Mat& F, const std::vector<cv::Point2d>& pr, const std::vector<cv::Point2d>& pc,
                         const std::vector<double>& sigma, std::vector<char>& inlier) {
  const cv::Matx33d f(F), ft = f.t();
  double score = 0;
  for (size_t i = 0; i < pr.size(); ++i) {
    const double s2 = sigma[i] * sigma[i];
    const cv::Vec3d l2 = f * cv::Vec3d(pr[i].x, pr[i].y, 1.0);   // line in cur
    const cv::Vec3d l1 = ft * cv::Vec3d(pc[i].x, pc[i].y, 1.0);  // line in ref
    const double n2 = l2[0] * pc[i].x + l2[1] * pc[i].y + l2[2];
    const double n1 = l1[0] * pr[i].x + l1[1] * pr[i].y + l1[2];
    const double d2 = n2 * n2 / (l2[0] * l2[0] + l2[1] * l2[1]) / s2;
    const double d1 = n1 * n1 / (l1[0] * l1[0] + l1[1] * l1[1]) / s2;
    inlier[i] = d1 < kChi2Fundamental && d2 < kChi2Fundamental;
    if (d1 < kChi2Fundamental) score += kScoreGamma - d1;
    if (d2 < kChi2Fundamental) score += kScoreGamma - d2;
  }
  return score;
}

struct Evaluated {
  int good = 0;
  double median_parallax_deg = 0;
  std::vector<Eigen::Vector3d> points;
  std::vector<char> ok;
};

Evaluated evaluate(const Candidate& c, const std::vector<Eigen::Vector2d>& xr, const std::vector<Eigen::Vector2d>& xc,
                   const std::vector<char>& inlier, const std::vector<double>& sigma, double fx, double fy) {
  Evaluated e;
  e.points.assign(xr.size(), Eigen::Vector3d::Zero());
  e.ok.assign(xr.size(), 0);
  SE3d T_cur_ref = SE3d::Identity();
  T_cur_ref.linear() = c.R;
  T_cur_ref.translation() = c.t;
  const Eigen::Vector3d center_cur = -(c.R.transpose() * c.t);
  std::vector<double> parallax;
  for (size_t i = 0; i < xr.size(); ++i) {
    if (!inlier[i]) continue;
    const auto p = triangulate_dlt(SE3d::Identity(), T_cur_ref, xr[i], xc[i]);
    if (!p) continue;
    const double s2 = sigma[i] * sigma[i];
    if (p->z() <= 0 || (T_cur_ref * *p).z() <= 0) continue;
    if (reprojection_error2(SE3d::Identity(), *p, xr[i], fx, fy) > kReprojChi2 * s2) continue;
    if (reprojection_error2(T_cur_ref, *p, xc[i], fx, fy) > kReprojChi2 * s2) continue;
    const double par = parallax_angle(*p, Eigen::Vector3d::Zero(), center_cur) * 180.0 / std::numbers::pi;
    if (par < kMinPointParallaxDeg) continue;
    parallax.push_back(par);
    e.points[i] = *p;
    e.ok[i] = 1;
    ++e.good;
  }
  if (!parallax.empty()) {
    std::nth_element(parallax.begin(), parallax.begin() + static_cast<long>(parallax.size() / 2), parallax.end());
    e.median_parallax_deg = parallax[parallax.size() / 2];
  }
  return e;
}

}  // namespace

TwoViewResult initialize_two_view(const std::vector<Eigen::Vector2d>& xn_ref, const std::vector<Eigen::Vector2d>& xn_cur,
                                  const std::vector<double>& sigma, double fx, double fy,
                                  const TrackingConfig& config) {
  TwoViewResult r;
  const size_t n = xn_ref.size();
  if (n != xn_cur.size() || n != sigma.size()) {
    r.reason = "internal: inconsistent match arrays";
    return r;
  }
  if (static_cast<int>(n) < config.init_min_matches) {
    r.reason = "too few matches with the reference frame (" + std::to_string(n) + " < " +
               std::to_string(config.init_min_matches) + ")";
    return r;
  }
  // Undistorted pixel coordinates without the principal point: K = diag(fx, fy, 1).
  std::vector<cv::Point2d> pr(n), pc(n);
  for (size_t i = 0; i < n; ++i) {
    pr[i] = {fx * xn_ref[i].x(), fy * xn_ref[i].y()};
    pc[i] = {fx * xn_cur[i].x(), fy * xn_cur[i].y()};
  }
  const cv::Mat H = cv::findHomography(pr, pc, cv::RANSAC, std::sqrt(kChi2Homography), cv::noArray(), 2000, 0.999);
  // The essential matrix from the 5-point solver is far more accurate than an 8-point F; F = K^-T E K^-1
  // is then scored like ORB-SLAM's fundamental matrix.
  std::vector<cv::Point2d> nr(n), nc(n);
  for (size_t i = 0; i < n; ++i) {
    nr[i] = {xn_ref[i].x(), xn_ref[i].y()};
    nc[i] = {xn_cur[i].x(), xn_cur[i].y()};
  }
  const double f_mean = 0.5 * (fx + fy);
  const cv::Mat E5 = cv::findEssentialMat(nr, nc, 1.0, cv::Point2d(0, 0), cv::USAC_ACCURATE, 0.999,
                                          std::sqrt(kChi2Fundamental) / f_mean);
  cv::Mat F;
  if (E5.rows == 3 && E5.cols == 3) {
    const cv::Mat K_inv = (cv::Mat_<double>(3, 3) << 1.0 / fx, 0, 0, 0, 1.0 / fy, 0, 0, 0, 1);
    F = K_inv.t() * E5 * K_inv;
  }
  std::vector<char> in_h(n, 0), in_f(n, 0);
  const double sh = H.empty() ? 0.0 : score_homography(H, pr, pc, sigma, in_h);
  const double sf = (F.empty() || F.rows != 3) ? 0.0 : score_fundamental(F.rowRange(0, 3), pr, pc, sigma, in_f);
  if (sh + sf <= 0) {
    r.reason = "neither a homography nor a fundamental matrix fits the matches";
    return r;
  }
  r.homography_ratio = sh / (sh + sf);
  r.used_homography = r.homography_ratio > kHomographyRatio;

  const cv::Matx33d K(fx, 0, 0, 0, fy, 0, 0, 0, 1);
  std::vector<Candidate> candidates;
  if (r.used_homography) {
    std::vector<cv::Mat> Rs, ts, ns;
    cv::decomposeHomographyMat(H, K, Rs, ts, ns);
    for (size_t i = 0; i < Rs.size(); ++i) {
      Candidate c;
      cv::cv2eigen(Rs[i], c.R);
      cv::cv2eigen(ts[i], c.t);
      if (c.t.norm() < 1e-9) continue;  // pure rotation: no baseline
      c.t.normalize();
      candidates.push_back(c);
    }
  } else {
    cv::Mat R1, R2, t;
    cv::decomposeEssentialMat(E5.rowRange(0, 3), R1, R2, t);
    for (const cv::Mat* R : {&R1, &R2}) {
      for (double sign : {1.0, -1.0}) {
        Candidate c;
        cv::cv2eigen(*R, c.R);
        cv::cv2eigen(t, c.t);
        c.t = sign * c.t.normalized();
        candidates.push_back(c);
      }
    }
  }
  const std::vector<char>& inliers = r.used_homography ? in_h : in_f;
  int best = -1, best_good = 0, second_good = 0;
  std::vector<Evaluated> evals;
  for (size_t i = 0; i < candidates.size(); ++i) {
    evals.push_back(evaluate(candidates[i], xn_ref, xn_cur, inliers, sigma, fx, fy));
    const int g = evals.back().good;
    if (g > best_good) {
      second_good = best_good;
      best_good = g;
      best = static_cast<int>(i);
    } else if (g > second_good) {
      second_good = g;
    }
  }
  const std::string model = r.used_homography ? "homography" : "fundamental matrix";
  if (best < 0 || best_good < config.init_min_points) {
    r.reason = model + ": too few triangulated points (" + std::to_string(best_good) + " < " +
               std::to_string(config.init_min_points) + ")";
    return r;
  }
  if (second_good > 0.75 * best_good) {
    r.reason = model + ": ambiguous pose (" + std::to_string(best_good) + " vs " + std::to_string(second_good) +
               " points for the two best solutions)";
    return r;
  }
  const Evaluated& e = evals[static_cast<size_t>(best)];
  r.median_parallax_deg = e.median_parallax_deg;
  if (e.median_parallax_deg < config.init_min_parallax_deg) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "not enough parallax yet (median %.2f deg < %.2f deg)", e.median_parallax_deg,
                  config.init_min_parallax_deg);
    r.reason = buf;
    return r;
  }
  r.T_cur_ref.linear() = candidates[static_cast<size_t>(best)].R;
  r.T_cur_ref.translation() = candidates[static_cast<size_t>(best)].t;
  r.points_ref = e.points;
  r.good = e.ok;
  r.num_good = e.good;
  r.ok = true;
  r.reason = "initialised from a " + model + " with " + std::to_string(e.good) + " points";
  return r;
}

}  // namespace qdslam
