// See epipolar_buckets.hpp.
#include "core/mapping/epipolar_buckets.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace qdslam {
namespace {

constexpr double kPi = std::numbers::pi;
// An epipole farther from the points than this many times their extent is treated as at infinity
// (the lines nearly parallel): its angles would lose the precision the bins rely on.
constexpr double kFarEpipole = 1e6;
// The distance a line may pass from the epipole (rounding in E * x) and still be answered from
// the bins; the points' bands are widened by it. A line farther away is answered by a full scan.
constexpr double kLinePad = 1e-3;
// Added to every angular half-width: far above the rounding of atan2 and of the folding below.
constexpr double kAnglePad = 1e-9;
// Points whose angular half-width would exceed this (those within ~10 bands of the epipole) are
// tested for every line instead of being spread over many bins.
constexpr double kMaxHalfAngle = 0.1;
// asin(x) <= kAsinSlope * x for 0 <= x <= sin(kMaxHalfAngle) (asin(x) / x grows with x, and is
// 1.00167 there): a bound as wide as asin's, without its cost on every point of every pair.
constexpr double kAsinSlope = 1.0017;

// An undirected line's angle in [0, pi).
double fold(double a) {
  if (a < 0.0) a += kPi;
  if (a >= kPi) a -= kPi;
  return a < 0.0 || a >= kPi ? 0.0 : a;
}

}  // namespace

EpipolarBuckets::EpipolarBuckets(std::vector<Point> points, double min_cell) : points_(std::move(points)) {
  build_grid(min_cell);
}

EpipolarBuckets::EpipolarBuckets(std::vector<Point> points, const Eigen::Vector3d& epipole, double min_cell)
    : points_(std::move(points)) {
  if (!build_angular(epipole)) build_grid(min_cell);
}

void EpipolarBuckets::build_grid(double min_cell) {
  cell_ = min_cell;
  if (points_.empty()) {
    cell_start_.assign(2, 0);
    return;
  }
  double u1 = points_[0].u, v1 = points_[0].v;
  u0_ = u1;
  v0_ = v1;
  for (const auto& p : points_) {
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
      {cell_, std::sqrt(3.0 * area / static_cast<double>(points_.size())), std::max(u1 - u0_, v1 - v0_) / 256.0});
  cols_ = static_cast<int>((u1 - u0_) / cell_) + 1;
  rows_ = static_cast<int>((v1 - v0_) / cell_) + 1;
  const auto cell_of = [&](const Point& p) {
    const int cx = std::min(cols_ - 1, static_cast<int>((p.u - u0_) / cell_));
    const int cy = std::min(rows_ - 1, static_cast<int>((p.v - v0_) / cell_));
    return cy * cols_ + cx;
  };
  cell_start_.assign(static_cast<std::size_t>(cols_ * rows_) + 1, 0);
  for (const auto& p : points_) ++cell_start_[static_cast<std::size_t>(cell_of(p)) + 1];
  for (std::size_t i = 1; i < cell_start_.size(); ++i) cell_start_[i] += cell_start_[i - 1];
  std::vector<Point> sorted(points_.size());
  std::vector<int> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (const auto& p : points_) sorted[static_cast<std::size_t>(fill[static_cast<std::size_t>(cell_of(p))]++)] = p;
  points_ = std::move(sorted);
}

bool EpipolarBuckets::build_angular(const Eigen::Vector3d& epipole) {
  if (points_.empty() || !epipole.allFinite() || epipole.z() == 0.0) return false;
  eu_ = epipole.x() / epipole.z();
  ev_ = epipole.y() / epipole.z();
  if (!std::isfinite(eu_) || !std::isfinite(ev_)) return false;
  double u0 = points_[0].u, u1 = u0, v0 = points_[0].v, v1 = v0;
  for (const auto& p : points_) {
    u0 = std::min(u0, p.u);
    u1 = std::max(u1, p.u);
    v0 = std::min(v0, p.v);
    v1 = std::max(v1, p.v);
  }
  const double extent = std::max({u1 - u0, v1 - v0, 1.0});
  if (std::hypot(eu_ - 0.5 * (u0 + u1), ev_ - 0.5 * (v0 + v1)) > kFarEpipole * extent) return false;

  // Each point's direction from the epipole and the half-width of the line angles that can pass
  // within its band (widened by kLinePad) of it.
  const std::size_t n = points_.size();
  std::vector<double> phi(n, 0.0), half(n, -1.0);  // half < 0: in always_
  std::vector<double> angles;
  const double max_ratio = std::sin(kMaxHalfAngle);
  for (std::size_t i = 0; i < n; ++i) {
    const double dx = points_[i].u - eu_, dy = points_[i].v - ev_;
    const double r = std::sqrt(dx * dx + dy * dy), b = std::sqrt(points_[i].band2) + kLinePad;
    if (!(b < r * max_ratio)) {
      always_.push_back(static_cast<int>(i));
      continue;
    }
    phi[i] = fold(std::atan2(dy, dx));
    half[i] = kAsinSlope * (b / r) + kAnglePad;
    angles.push_back(phi[i]);
  }
  angular_ = true;
  if (angles.empty()) return true;  // every point is tested for every line

  // The shortest arc of the half turn that holds every direction: after the largest gap.
  std::sort(angles.begin(), angles.end());
  double gap = angles.front() + kPi - angles.back();
  start_ = angles.front();
  for (std::size_t i = 1; i < angles.size(); ++i)
    if (angles[i] - angles[i - 1] > gap) {
      gap = angles[i] - angles[i - 1];
      start_ = angles[i];
    }
  const double arc = kPi - gap;
  double max_half = 0.0;
  std::vector<double> widths;
  for (std::size_t i = 0; i < n; ++i)
    if (half[i] >= 0.0) {
      max_half = std::max(max_half, half[i]);
      widths.push_back(2.0 * half[i]);
    }
  // Linear bins over the arc and the half-widths beyond its ends, unless the arc covers so much of
  // the half turn that intervals can wrap around it (then the bins cover the half turn, wrapping).
  circular_ = arc + 2.0 * max_half > 0.5 * kPi;
  double range = 0.0;
  if (circular_) {
    start_ = 0.0;
    s_lo_ = 0.0;
    range = kPi;
  } else {
    s_lo_ = -max_half;
    range = arc + 2.0 * max_half;
  }
  // Bins about as wide as a typical interval: most points fall in one or two, and a query's bin
  // holds few points that are not near its line. At most 4 bins per point.
  std::nth_element(widths.begin(), widths.begin() + static_cast<std::ptrdiff_t>(widths.size() / 2), widths.end());
  const double typical = widths[widths.size() / 2];
  const double max_bins = 4.0 * static_cast<double>(widths.size()) + 16.0;
  bins_ = static_cast<int>(std::clamp(std::ceil(range / std::max(typical, 1e-300)), 1.0, max_bins));
  bin_width_ = range / bins_;

  // Each point in every bin its interval [s - half, s + half] overlaps (modulo the half turn).
  const auto for_bins = [&](std::size_t i, auto&& f) {
    double s = phi[i] - start_;
    if (s < 0.0) s += kPi;
    const auto lo = static_cast<long long>(std::floor((s - half[i] - s_lo_) / bin_width_));
    const auto hi = static_cast<long long>(std::floor((s + half[i] - s_lo_) / bin_width_));
    if (circular_) {
      if (hi - lo + 1 >= bins_) {
        for (int k = 0; k < bins_; ++k) f(k);
        return;
      }
      for (long long k = lo; k <= hi; ++k) f(static_cast<int>(((k % bins_) + bins_) % bins_));
    } else {
      for (long long k = std::max(0LL, lo); k <= std::min<long long>(bins_ - 1, hi); ++k) f(static_cast<int>(k));
    }
  };
  bin_start_.assign(static_cast<std::size_t>(bins_) + 1, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (half[i] >= 0.0) for_bins(i, [&](int k) { ++bin_start_[static_cast<std::size_t>(k) + 1]; });
  for (std::size_t k = 1; k < bin_start_.size(); ++k) bin_start_[k] += bin_start_[k - 1];
  bin_items_.resize(static_cast<std::size_t>(bin_start_.back()));
  std::vector<int> fill(bin_start_.begin(), bin_start_.end() - 1);
  for (std::size_t i = 0; i < n; ++i)
    if (half[i] >= 0.0)
      for_bins(i, [&](int k) {
        bin_items_[static_cast<std::size_t>(fill[static_cast<std::size_t>(k)]++)] = static_cast<int>(i);
      });
  return true;
}

void EpipolarBuckets::near_line(const Eigen::Vector3d& line, std::vector<const Point*>& out) const {
  out.clear();
  if (points_.empty()) return;
  const double norm = std::hypot(line.x(), line.y());
  if (!(norm > 0) || !std::isfinite(norm) || !std::isfinite(line.z())) return;
  const double nx = line.x() / norm, ny = line.y() / norm, c = line.z() / norm;
  if (!angular_) {
    grid_near_line(nx, ny, c, out);
    return;
  }
  const auto test = [&](int i) {
    const Point& p = points_[static_cast<std::size_t>(i)];
    const double d = nx * p.u + ny * p.v + c;
    if (d * d <= p.band2) out.push_back(&p);
  };
  if (!(std::abs(nx * eu_ + ny * ev_ + c) <= kLinePad)) {  // not through the epipole: every point
    for (std::size_t i = 0; i < points_.size(); ++i) test(static_cast<int>(i));
    return;
  }
  for (int i : always_) test(i);
  if (bins_ == 0) return;
  // The line's direction (-ny, nx), as an angle of the bins' coordinate.
  double s = fold(std::atan2(nx, -ny)) - start_;
  if (s < 0.0) s += kPi;
  if (!circular_ && s > s_lo_ + bins_ * bin_width_) s -= kPi;
  const auto k = static_cast<long long>(std::floor((s - s_lo_) / bin_width_));
  long long bin = k;
  if (circular_) {
    bin = std::clamp<long long>(k, 0, bins_ - 1);
  } else if (k < 0 || k >= bins_) {
    return;
  }
  for (int j = bin_start_[static_cast<std::size_t>(bin)]; j < bin_start_[static_cast<std::size_t>(bin) + 1]; ++j)
    test(bin_items_[static_cast<std::size_t>(j)]);
}

void EpipolarBuckets::grid_near_line(double nx, double ny, double c, std::vector<const Point*>& out) const {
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
