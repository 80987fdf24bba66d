// Trimmed scaled ICP against a mesh, with Anderson acceleration (see icp.hpp).
#include "core/eval/icp.hpp"

#include <Eigen/Geometry>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <numeric>
#include <string>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/eval/alignment.hpp"

namespace qdslam {
namespace {

using Vec7 = Eigen::Matrix<double, 7, 1>;

void check_options(const IcpOptions& o) {
  if (o.max_iterations < 1)
    throw ConfigError("icp.max_iterations = " + std::to_string(o.max_iterations) + ": must be >= 1");
  if (!(o.relative_tolerance >= 0.0))
    throw ConfigError("icp.relative_tolerance = " + std::to_string(o.relative_tolerance) + ": must be >= 0");
  if (!(o.inlier_fraction > 0.0 && o.inlier_fraction <= 1.0))
    throw ConfigError("icp.inlier_fraction = " + std::to_string(o.inlier_fraction) + ": must be in (0, 1]");
  if (o.max_points < 3) throw ConfigError("icp.max_points = " + std::to_string(o.max_points) + ": must be >= 3");
  if (o.anderson_depth < 0)
    throw ConfigError("icp.anderson_depth = " + std::to_string(o.anderson_depth) + ": must be >= 0");
}

// Transforms as 7-vectors relative to the initial one, so that the iterates can be combined
// linearly: T(x) = E(x) ∘ T₀ with E(x)(p) = e^{x₀/L}·Exp(x₁..₃/L)·(p − c) + c + x₄..₆, where c and L
// are the centroid and RMS radius of the initially placed cloud. Every coordinate is then a
// displacement of the cloud in mesh units, and rotation about c does not couple to translation.
class Chart {
 public:
  Chart(const Sim3& initial, const std::vector<Eigen::Vector3d>& pts) : initial_(initial) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (const auto& p : pts) sum += initial * p;
    centre_ = sum / static_cast<double>(pts.size());
    double sq = 0.0;
    for (const auto& p : pts) sq += (initial * p - centre_).squaredNorm();
    length_ = std::max(std::sqrt(sq / static_cast<double>(pts.size())), 1e-12);
  }

  double length() const { return length_; }

  Sim3 transform(const Vec7& x) const {
    Sim3 E;
    E.s = std::exp(x(0) / length_);
    const Eigen::Vector3d w = x.segment<3>(1) / length_;
    const double angle = w.norm();
    E.R = angle > 0.0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
    E.t = centre_ + Eigen::Vector3d(x.tail<3>()) - E.s * (E.R * centre_);
    return E * initial_;
  }

  Vec7 params(const Sim3& T) const {
    const Sim3 E = T * initial_.inverse();
    const Eigen::AngleAxisd aa(E.R);
    Vec7 x;
    x(0) = std::log(E.s) * length_;
    x.segment<3>(1) = aa.angle() * aa.axis() * length_;
    x.tail<3>() = E.t - centre_ + E.s * (E.R * centre_);
    return x;
  }

 private:
  Sim3 initial_;
  Eigen::Vector3d centre_;
  double length_ = 1.0;
};

// One ICP pass at T: closest points, trimming, inlier RMS and the Umeyama update.
class Pass {
 public:
  Pass(const std::vector<Eigen::Vector3d>& pts, const MeshDistance& mesh, const IcpOptions& o)
      : pts_(pts), mesh_(mesh), options_(o), moved_(pts.size()), order_(pts.size()) {
    keep_ = std::clamp(static_cast<std::size_t>(std::ceil(o.inlier_fraction * static_cast<double>(pts.size()))),
                       std::size_t{3}, pts.size());
    src_.resize(keep_);
    dst_.resize(keep_);
  }

  // Returns the inlier RMS at T and writes the plain ICP successor of T.
  double run(const Sim3& T, Sim3& next) {
    for (std::size_t i = 0; i < pts_.size(); ++i) moved_[i] = T * pts_[i];
    mesh_.closest_all(moved_, closest_);  // the previous answers serve as hints
    std::iota(order_.begin(), order_.end(), std::size_t{0});
    std::nth_element(order_.begin(), order_.begin() + static_cast<std::ptrdiff_t>(keep_ - 1), order_.end(),
                     [this](std::size_t a, std::size_t b) { return closest_[a].distance < closest_[b].distance; });
    double sum_sq = 0.0;
    for (std::size_t k = 0; k < keep_; ++k) {
      const std::size_t i = order_[k];
      src_[k] = moved_[i];
      dst_[k] = closest_[i].point;
      sum_sq += closest_[i].distance * closest_[i].distance;
    }
    next = umeyama_alignment(src_, dst_, options_.estimate_scale) * T;
    return std::sqrt(sum_sq / static_cast<double>(keep_));
  }

 private:
  const std::vector<Eigen::Vector3d>& pts_;
  const MeshDistance& mesh_;
  const IcpOptions& options_;
  std::size_t keep_ = 0;
  std::vector<Eigen::Vector3d> moved_;
  std::vector<MeshPoint> closest_;
  std::vector<std::size_t> order_;
  std::vector<Eigen::Vector3d> src_;
  std::vector<Eigen::Vector3d> dst_;
};

}  // namespace

IcpResult icp_to_mesh(const std::vector<Eigen::Vector3d>& cloud, const MeshDistance& mesh, const Sim3& initial,
                      const IcpOptions& options) {
  check_options(options);
  if (cloud.size() < 3) throw InputError("ICP needs at least 3 points, got " + std::to_string(cloud.size()));

  const std::size_t stride = (cloud.size() + options.max_points - 1) / options.max_points;
  std::vector<Eigen::Vector3d> pts;
  for (std::size_t i = 0; i < cloud.size(); i += stride) pts.push_back(cloud[i]);

  IcpResult result;
  result.points_used = pts.size();
  const Chart chart(initial, pts);
  Pass pass(pts, mesh, options);

  // Anderson acceleration (type II, as in Pavlov et al., "AA-ICP", 2018) of the fixed-point map
  // x -> g(x) = params(ICP step from T(x)): a least-squares combination of the last few steps.
  // Plain point-to-point ICP shrinks the error by only a few percent per pass once the cloud slides
  // along a smooth surface; the combination removes those slow directions in a handful of passes.
  // A combined step that raises the RMS is discarded for the plain step (the method stays
  // monotone), so the answer is the plain ICP fixed point, only reached sooner.
  std::deque<Vec7> hist_g;
  std::deque<Vec7> hist_f;
  Vec7 x = Vec7::Zero();
  bool accelerated = false;
  double prev_rms = std::numeric_limits<double>::infinity();
  Vec7 prev_g = x;
  Sim3 next;
  for (int iter = 0; iter < options.max_iterations; ++iter) {
    const double rms = pass.run(chart.transform(x), next);
    result.iterations = iter + 1;
    if (accelerated && rms > prev_rms) {
      log().debug("icp pass {}: accelerated step rejected (rms {:.9g} > {:.9g})", iter + 1, rms, prev_rms);
      x = prev_g;
      hist_g.clear();
      hist_f.clear();
      accelerated = false;
      continue;
    }
    result.rms_history.push_back(rms);
    log().debug("icp pass {}: inlier rms {:.9g}", iter + 1, rms);
    const Vec7 g = chart.params(next);
    // An RMS of 1e-12 of the cloud's size is rounding: exact data would otherwise run to the limit.
    const bool done = rms <= 1e-12 * chart.length() ||
                      (std::isfinite(prev_rms) && std::abs(prev_rms - rms) <= options.relative_tolerance * prev_rms);
    prev_rms = rms;
    prev_g = g;
    if (done) {
      result.converged = true;
      break;
    }
    hist_g.push_back(g);
    hist_f.push_back(g - x);
    if (hist_g.size() > static_cast<std::size_t>(options.anderson_depth) + 1) {
      hist_g.pop_front();
      hist_f.pop_front();
    }
    accelerated = hist_g.size() >= 2;
    if (!accelerated) {
      x = g;
      continue;
    }
    const auto m = static_cast<Eigen::Index>(hist_g.size() - 1);
    Eigen::Matrix<double, 7, Eigen::Dynamic> dF(7, m);
    Eigen::Matrix<double, 7, Eigen::Dynamic> dG(7, m);
    for (Eigen::Index k = 0; k < m; ++k) {
      dF.col(k) = hist_f[static_cast<std::size_t>(k + 1)] - hist_f[static_cast<std::size_t>(k)];
      dG.col(k) = hist_g[static_cast<std::size_t>(k + 1)] - hist_g[static_cast<std::size_t>(k)];
    }
    const Eigen::VectorXd gamma = dF.colPivHouseholderQr().solve(hist_f.back());
    x = g - dG * gamma;
    if (!x.allFinite()) {
      x = g;
      accelerated = false;
    }
  }
  // prev_g is the plain ICP step from the best evaluated iterate: never worse than that iterate.
  result.transform = chart.transform(prev_g);
  return result;
}

void to_json(nlohmann::json& j, const IcpResult& r) {
  j = nlohmann::json{{"transform", r.transform},
                     {"iterations", r.iterations},
                     {"converged", r.converged},
                     {"points_used", r.points_used},
                     {"rms_history", r.rms_history}};
}

}  // namespace qdslam
