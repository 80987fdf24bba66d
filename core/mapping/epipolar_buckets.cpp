// See epipolar_buckets.hpp.
#include "core/mapping/epipolar_buckets.hpp"

#include <algorithm>
#include <cmath>

namespace qdslam {

EpipolarBuckets::EpipolarBuckets(std::vector<Point> points, double min_cell) : cell_(min_cell) {
  if (points.empty()) {
    cell_start_.assign(2, 0);
    return;
  }
  double u1 = points[0].u, v1 = points[0].v;
  u0_ = u1;
  v0_ = v1;
  for (const auto& p : points) {
    u0_ = std::min(u0_, p.u);
    v0_ = std::min(v0_, p.v);
    u1 = std::max(u1, p.u);
    v1 = std::max(v1, p.v);
    max_band_ = std::max(max_band_, std::sqrt(p.band2));
  }
  // About three points per cell: finer cells cost more per line (each lane of cells is a few
  // operations) than they save in point tests. Never more than 256 cells a side.
  const double area = std::max(1.0, (u1 - u0_) * (v1 - v0_));
  cell_ = std::max(
      {cell_, std::sqrt(3.0 * area / static_cast<double>(points.size())), std::max(u1 - u0_, v1 - v0_) / 256.0});
  cols_ = static_cast<int>((u1 - u0_) / cell_) + 1;
  rows_ = static_cast<int>((v1 - v0_) / cell_) + 1;
  const auto cell_of = [&](const Point& p) {
    const int cx = std::min(cols_ - 1, static_cast<int>((p.u - u0_) / cell_));
    const int cy = std::min(rows_ - 1, static_cast<int>((p.v - v0_) / cell_));
    return cy * cols_ + cx;
  };
  cell_start_.assign(static_cast<std::size_t>(cols_ * rows_) + 1, 0);
  for (const auto& p : points) ++cell_start_[static_cast<std::size_t>(cell_of(p)) + 1];
  for (std::size_t i = 1; i < cell_start_.size(); ++i) cell_start_[i] += cell_start_[i - 1];
  points_.resize(points.size());
  std::vector<int> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (const auto& p : points) points_[static_cast<std::size_t>(fill[static_cast<std::size_t>(cell_of(p))]++)] = p;
}

void EpipolarBuckets::near_line(const Eigen::Vector3d& line, std::vector<const Point*>& out) const {
  out.clear();
  if (points_.empty()) return;
  const double norm = std::hypot(line.x(), line.y());
  if (!(norm > 0) || !std::isfinite(norm) || !std::isfinite(line.z())) return;
  const double nx = line.x() / norm, ny = line.y() / norm, c = line.z() / norm;
  const auto test_cell = [&](int cx, int cy) {
    const auto k = static_cast<std::size_t>(cy * cols_ + cx);
    for (int i = cell_start_[k]; i < cell_start_[k + 1]; ++i) {
      const Point& p = points_[static_cast<std::size_t>(i)];
      const double d = nx * p.u + ny * p.v + c;
      if (d * d <= p.band2) out.push_back(&p);
    }
  };
  // Walk the cells along the line's dominant direction; in each column (row) the band covers the
  // line's extent over the column widened by max_band / |cos| of the line's slope.
  const bool by_column = std::abs(ny) >= std::abs(nx);
  const int lanes = by_column ? cols_ : rows_;
  const int across = by_column ? rows_ : cols_;
  const double a = by_column ? nx : ny, b = by_column ? ny : nx;  // a*s + b*t + c = 0, |b| >= |a|
  const double s0 = by_column ? u0_ : v0_, t0 = by_column ? v0_ : u0_;
  const double widen = max_band_ / std::abs(b);
  const double span = static_cast<double>(across);
  for (int lane = 0; lane < lanes; ++lane) {
    const double sa = s0 + lane * cell_, sb = sa + cell_;
    const double ta = -(a * sa + c) / b, tb = -(a * sb + c) / b;
    const double lo = std::min(ta, tb) - widen, hi = std::max(ta, tb) + widen;
    // Clamped as doubles first: a line far outside the grid must not overflow the int cast.
    const int first = static_cast<int>(std::clamp(std::floor((lo - t0) / cell_), 0.0, span));
    const int last = static_cast<int>(std::clamp(std::floor((hi - t0) / cell_), -1.0, span - 1.0));
    for (int k = first; k <= last; ++k) {
      if (by_column) {
        test_cell(lane, k);
      } else {
        test_cell(k, lane);
      }
    }
  }
}

}  // namespace qdslam
