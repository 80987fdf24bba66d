// Ray tables, epipolar sampling in the raw (distorted) images and two-ray triangulation.
#include "core/dense/epipolar.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <limits>
#include <cmath>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

// Upper bound of samples along one segment: a full image diagonal at 0.5 px spacing, twice.
constexpr int kMaxSegmentSamples = 8192;

bool same_intrinsics(const CameraIntrinsics& a, const CameraIntrinsics& b) {
  return a.width == b.width && a.height == b.height && a.fx == b.fx && a.fy == b.fy && a.cx == b.cx &&
         a.cy == b.cy && a.dist == b.dist;
}

}  // namespace

RayTable::RayTable(const PinholeCamera& camera)
    : k_(camera.intrinsics()), distorted_(camera.intrinsics().has_distortion()), width_(camera.width()),
      height_(camera.height()) {
  const std::size_t n = static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
  xy_.assign(2 * n, 0.0);
  ok_.assign(n, 0);
  tbb::parallel_for(0, height_, [&](int y) {
    for (int x = 0; x < width_; ++x) {
      const std::size_t i = index(x, y);
      const auto r = camera.unproject(Eigen::Vector2d(x, y));
      if (!r) continue;
      xy_[2 * i] = r->x();
      xy_[2 * i + 1] = r->y();
      ok_[i] = 1;
    }
  });
}

bool RayTable::matches(const CameraIntrinsics& k) const { return same_intrinsics(k, k_); }

std::optional<Eigen::Vector2d> RayTable::normalized(const Eigen::Vector2d& px) const {
  if (!(px.x() >= 0.0 && px.y() >= 0.0 && px.x() <= width_ - 1 && px.y() <= height_ - 1)) return std::nullopt;
  if (!distorted_) return Eigen::Vector2d((px.x() - k_.cx) / k_.fx, (px.y() - k_.cy) / k_.fy);
  const int x0 = std::min(static_cast<int>(px.x()), width_ - 2), y0 = std::min(static_cast<int>(px.y()), height_ - 2);
  const double fx = px.x() - x0, fy = px.y() - y0;
  if (!valid(x0, y0) || !valid(x0 + 1, y0) || !valid(x0, y0 + 1) || !valid(x0 + 1, y0 + 1)) return std::nullopt;
  return (1 - fy) * ((1 - fx) * normalized(x0, y0) + fx * normalized(x0 + 1, y0)) +
         fy * ((1 - fx) * normalized(x0, y0 + 1) + fx * normalized(x0 + 1, y0 + 1));
}

PairGeometry::PairGeometry(const PinholeCamera& first, const PinholeCamera& second, const SE3d& T_second_first,
                           std::shared_ptr<const RayTable> rays_first, std::shared_ptr<const RayTable> rays_second)
    : first_(first), second_(second), R_(T_second_first.linear()), t_(T_second_first.translation()),
      rays_first_(std::move(rays_first)), rays_second_(std::move(rays_second)) {
  if (!rays_first_ || !rays_second_ || !rays_first_->matches(first.intrinsics()) ||
      !rays_second_->matches(second.intrinsics()))
    throw InputError("PairGeometry: the ray tables were not built for the pair's cameras");
  center_second_in_first_ = -R_.transpose() * t_;
}

Eigen::Vector3d PairGeometry::point_first(int x, int y, double z) const {
  const Eigen::Vector2d xn = rays_first_->normalized(x, y);
  return Eigen::Vector3d(xn.x(), xn.y(), 1.0) * z;
}

std::optional<Eigen::Vector2d> PairGeometry::project_second(const Eigen::Vector3d& p_first) const {
  return second_.project(R_ * p_first + t_);
}

std::vector<cv::Point> PairGeometry::epipolar_candidates(int x, int y, double depth_min, double depth_max,
                                                         double band_px, int border) const {
  std::vector<cv::Point> out;
  if (!rays_first_->valid(x, y) || !(depth_min > 0.0) || !(depth_max > depth_min)) return out;
  const Eigen::Vector2d xn = rays_first_->normalized(x, y);
  const Eigen::Vector3d a = R_ * Eigen::Vector3d(xn.x(), xn.y(), 1.0);
  // z * a + t = z * (a + rho * t) with rho = 1 / z: the homogeneous image point is linear in rho.
  auto project_rho = [&](double rho) -> std::optional<Eigen::Vector2d> {
    const Eigen::Vector3d h = a + rho * t_;
    if (!(h.z() > 1e-12)) return std::nullopt;
    return second_.project(h);
  };
  const double rho_far = 1.0 / depth_max, rho_near = 1.0 / depth_min;
  const auto p_far = project_rho(rho_far), p_near = project_rho(rho_near);
  double length = 0.0;
  if (p_far && p_near) length = (*p_near - *p_far).norm();
  const int steps = std::clamp(static_cast<int>(std::ceil(2.0 * length)), 1, kMaxSegmentSamples);

  const int w = second_.width(), h = second_.height();
  auto inside = [&](const cv::Point& p) { return p.x >= border && p.y >= border && p.x < w - border && p.y < h - border; };
  std::vector<Eigen::Vector2d> curve;  // float positions, far to near
  curve.reserve(static_cast<std::size_t>(steps) + 1);
  for (int k = 0; k <= steps; ++k) {
    const auto p = project_rho(rho_far + (rho_near - rho_far) * k / steps);
    if (p && p->allFinite() && std::abs(p->x()) < 1e6 && std::abs(p->y()) < 1e6) curve.push_back(*p);
  }
  if (curve.empty()) return out;

  auto push = [&](const Eigen::Vector2d& p) {
    const cv::Point q(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
    if (!out.empty() && out.back() == q) return;
    out.push_back(q);
  };
  // Extends from `end` away from `inner` by band_px pixels, one pixel at a time.
  auto extend = [&](const Eigen::Vector2d& end, const Eigen::Vector2d& inner, bool reverse) {
    Eigen::Vector2d dir = end - inner;
    if (dir.norm() < 1e-9) return;
    dir.normalize();
    const int n = static_cast<int>(std::floor(band_px));
    if (reverse) {
      for (int k = n; k >= 1; --k) push(end + k * dir);
    } else {
      for (int k = 1; k <= n; ++k) push(end + k * dir);
    }
  };
  if (curve.size() >= 2) extend(curve.front(), curve[1], true);
  for (std::size_t i = 0; i < curve.size(); ++i) {
    // Uniform inverse-depth steps are <= 0.5 px on nearly all of the segment; where perspective
    // stretches them, fill the gap on the straight chord so no pixel of the curve is skipped.
    if (i > 0) {
      const Eigen::Vector2d d = curve[i] - curve[i - 1];
      const int gap = static_cast<int>(std::ceil(std::max(std::abs(d.x()), std::abs(d.y()))));
      for (int g = 1; g < gap; ++g) push(curve[i - 1] + d * (static_cast<double>(g) / gap));
    }
    push(curve[i]);
  }
  if (curve.size() >= 2) extend(curve.back(), curve[curve.size() - 2], false);
  out.erase(std::remove_if(out.begin(), out.end(), [&](const cv::Point& p) { return !inside(p); }), out.end());
  return out;
}

std::optional<PairGeometry::LocalLine> PairGeometry::local_line(int x, int y, double z) const {
  if (!rays_first_->valid(x, y) || !(z > 0.0)) return std::nullopt;
  const Eigen::Vector2d xn = rays_first_->normalized(x, y);
  const Eigen::Vector3d a = R_ * Eigen::Vector3d(xn.x(), xn.y(), 1.0);
  const double rho = 1.0 / z;
  const auto p0 = second_.project(a + rho * t_);
  const auto p1 = second_.project(a + rho * (1.0 + 1e-3) * t_);
  if (!p0 || !p1) return std::nullopt;
  const Eigen::Vector2d d = *p1 - *p0;
  const double n = d.norm();
  if (!(n > 1e-9) || !std::isfinite(n)) return std::nullopt;
  return LocalLine{*p0, d / n};
}

std::optional<Triangulated> PairGeometry::triangulate(int x, int y, const Eigen::Vector2d& second_px) const {
  if (!rays_first_->valid(x, y)) return std::nullopt;
  const auto x2 = rays_second_->normalized(second_px);
  if (!x2) return std::nullopt;
  const Eigen::Vector2d xn = rays_first_->normalized(x, y);
  const Eigen::Vector3d r1(xn.x(), xn.y(), 1.0), r2(x2->x(), x2->y(), 1.0);
  const Eigen::Vector3d a = R_ * r1;
  // z * a + t parallel to r2  <=>  z * (r2 x a) = -(r2 x t); least squares in z.
  const Eigen::Vector3d c = r2.cross(a), e = r2.cross(t_);
  const double den = c.squaredNorm();
  if (!(den > 1e-18)) return std::nullopt;
  const double z = -c.dot(e) / den;
  const Eigen::Vector3d p1 = z * r1, p2 = z * a + t_;
  if (!(z > 0.0) || !(p2.z() > 0.0) || !p1.allFinite()) return std::nullopt;
  Triangulated out;
  out.depth = z;
  const Eigen::Vector3d ray2 = p1 - center_second_in_first_;
  const double cosang = p1.dot(ray2) / (p1.norm() * ray2.norm());
  out.parallax_deg = std::acos(std::clamp(cosang, -1.0, 1.0)) * 180.0 / M_PI;
  const auto proj = second_.project(p2);
  if (!proj) return std::nullopt;
  out.reprojection_px = (*proj - second_px).norm();
  // d(p2)/dz = a; the image velocity of the projection through the pinhole part of the model.
  const double iz = 1.0 / p2.z();
  const double du = second_.intrinsics().fx * (a.x() - p2.x() * iz * a.z()) * iz;
  const double dv = second_.intrinsics().fy * (a.y() - p2.y() * iz * a.z()) * iz;
  const double speed = std::hypot(du, dv);
  out.depth_per_px = speed > 0.0 ? 1.0 / speed : std::numeric_limits<double>::infinity();
  return out;
}

}  // namespace qdslam
