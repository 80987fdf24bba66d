// Interpolation of enclosed holes in a keyframe's consistent depth (see hole_fill.hpp).
#include "core/dense/hole_fill.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

// A filled depth must lie within the depths of its support, widened by this factor both ways.
constexpr double kDepthRangeMargin = 1.25;
// Below this many support cells the fit is a plane instead of a quadric.
constexpr std::size_t kMinQuadricSamples = 12;
// Support weight: a Gaussian of the distance with this fraction of the radius as its sigma.
constexpr double kSigmaFraction = 0.3;

struct Cell {
  int n = 0;                           // measured pixels
  double u = 0.0, v = 0.0, inv = 0.0;  // sums, then means: normalised coordinates, inverse depth
  double z_min = std::numeric_limits<double>::infinity(), z_max = 0.0;
};

struct Offset {
  int dx = 0, dy = 0;
  unsigned sector = 0;  // of 8 directions
  double weight = 0.0;  // by distance
};

struct Sample {
  double u = 0.0, v = 0.0, inv = 0.0, weight = 0.0;
};

constexpr int kTerms = 6;
using Basis = Eigen::Matrix<double, kTerms, 1>;
// [1, du, dv, du^2, du dv, dv^2] (the first three for a plane). A cubic fits the rim of a hole
// more often but swings inside it (default sweep, one point per 2x2 block: interpolated points
// 0.73 instead of 0.51 mm RMSE).
Basis basis(double du, double dv) {
  Basis b;
  b << 1.0, du, dv, du * du, du * dv, dv * dv;
  return b;
}

}  // namespace

std::vector<ConsistentPoint> fill_holes(std::span<const ConsistentPoint> points, const RayTable& rays,
                                        const HoleFillOptions& o, const cv::Mat& excluded) {
  std::vector<ConsistentPoint> out;
  const int w = rays.width(), h = rays.height();
  if (!excluded.empty() && (excluded.type() != CV_8UC1 || excluded.cols != w || excluded.rows != h))
    throw InputError("fill_holes: the excluded mask is " + std::to_string(excluded.cols) + "x" +
                     std::to_string(excluded.rows) + " of type " + std::to_string(excluded.type()) + ", the rays " +
                     std::to_string(w) + "x" + std::to_string(h) + " (8-bit single-channel expected)");
  const int block = std::max(1, o.block_px);
  // A multiple of the block: blocks never straddle cells.
  const int c = std::max(block, (o.cell_px + block - 1) / block * block);
  if (w <= 0 || h <= 0 || points.empty() || !(o.radius_px >= c) || o.min_sectors < 1) return out;
  const std::size_t npix = static_cast<std::size_t>(w) * static_cast<std::size_t>(h);
  const int gw = (w + c - 1) / c, gh = (h + c - 1) / c;

  std::vector<std::uint8_t> measured(npix, 0);
  std::vector<Cell> cells(static_cast<std::size_t>(gw) * static_cast<std::size_t>(gh));
  for (const ConsistentPoint& p : points) {
    if (p.pixel >= npix || !(p.depth > 0.0f) || !std::isfinite(p.depth)) continue;
    const int x = static_cast<int>(p.pixel % static_cast<std::uint32_t>(w));
    const int y = static_cast<int>(p.pixel / static_cast<std::uint32_t>(w));
    measured[p.pixel] = 1;
    Cell& cell =
        cells[static_cast<std::size_t>(y / c) * static_cast<std::size_t>(gw) + static_cast<std::size_t>(x / c)];
    const Eigen::Vector2d xn = rays.normalized(x, y);
    ++cell.n;
    cell.u += xn.x();
    cell.v += xn.y();
    cell.inv += 1.0 / p.depth;
    cell.z_min = std::min<double>(cell.z_min, p.depth);
    cell.z_max = std::max<double>(cell.z_max, p.depth);
  }
  for (Cell& cell : cells) {
    if (cell.n == 0) continue;
    cell.u /= cell.n;
    cell.v /= cell.n;
    cell.inv /= cell.n;
  }

  // The cells within the radius: offset, direction and distance weight.
  const int rc = static_cast<int>(std::ceil(o.radius_px / c));
  const double sigma = kSigmaFraction * o.radius_px;
  std::vector<Offset> enclosing;
  for (int dy = -rc; dy <= rc; ++dy)
    for (int dx = -rc; dx <= rc; ++dx) {
      const double d = std::hypot(dx, dy) * c;
      if (d == 0.0 || d > o.radius_px) continue;
      const double turn = (std::atan2(dy, dx) + std::numbers::pi) / (2.0 * std::numbers::pi);
      enclosing.push_back(
          {dx, dy, static_cast<unsigned>(std::floor(turn * 8.0)) % 8u, std::exp(-0.5 * (d / sigma) * (d / sigma))});
    }
  auto at = [&](int x, int y) -> Cell& {
    return cells[static_cast<std::size_t>(y) * static_cast<std::size_t>(gw) + static_cast<std::size_t>(x)];
  };
  auto inside = [&](int x, int y) { return x >= 0 && y >= 0 && x < gw && y < gh; };

  // Each hole cell: its support, one pass over the cells around it; filled only when that support
  // encloses it (the rim of the measured area stays open) and fits one smooth surface.
  const int hole_below = c * c / 4;
  const unsigned min_sectors = static_cast<unsigned>(std::min(o.min_sectors, 8));

  // Most hole cells lie far outside the measured area (the empty part of the view) or on its rim:
  // a summed-area table of the support cells rejects them before the pass over the radius. Each
  // occupied sector needs a support cell of its own, and sectors 0-3 lie in dy <= 0, 4-7 in dy >= 0,
  // {0, 1, 6, 7} in dx <= 0 and 2-5 in dx >= 0 (sector k spans the angles [-pi + k pi/4, -pi +
  // (k + 1) pi/4)): a cell with fewer than min_sectors support cells within its radius's box, or
  // fewer than min_sectors - 4 in one of the box's four halves, cannot pass the sector test.
  const int gw1 = gw + 1;
  std::vector<int> sat(static_cast<std::size_t>(gw1) * static_cast<std::size_t>(gh + 1), 0);
  for (int y = 0; y < gh; ++y)
    for (int x = 0; x < gw; ++x)
      sat[static_cast<std::size_t>(y + 1) * gw1 + x + 1] =
          (at(x, y).n >= o.min_cell_support ? 1 : 0) + sat[static_cast<std::size_t>(y) * gw1 + x + 1] +
          sat[static_cast<std::size_t>(y + 1) * gw1 + x] - sat[static_cast<std::size_t>(y) * gw1 + x];
  // Support cells in the grid box [x0, x1] x [y0, y1], clipped to the grid.
  auto box = [&](int x0, int y0, int x1, int y1) {
    x0 = std::max(x0, 0), y0 = std::max(y0, 0), x1 = std::min(x1, gw - 1), y1 = std::min(y1, gh - 1);
    if (x0 > x1 || y0 > y1) return 0;
    return sat[static_cast<std::size_t>(y1 + 1) * gw1 + x1 + 1] - sat[static_cast<std::size_t>(y0) * gw1 + x1 + 1] -
           sat[static_cast<std::size_t>(y1 + 1) * gw1 + x0] + sat[static_cast<std::size_t>(y0) * gw1 + x0];
  };
  const int half_needed = static_cast<int>(min_sectors) - 4;
  auto may_be_enclosed = [&](int cx, int cy) {
    if (box(cx - rc, cy - rc, cx + rc, cy + rc) < static_cast<int>(min_sectors)) return false;
    if (half_needed <= 0) return true;
    return box(cx - rc, cy - rc, cx + rc, cy) >= half_needed && box(cx - rc, cy, cx + rc, cy + rc) >= half_needed &&
           box(cx - rc, cy - rc, cx, cy + rc) >= half_needed && box(cx, cy - rc, cx + rc, cy + rc) >= half_needed;
  };
  std::vector<Sample> samples;
  samples.reserve(enclosing.size());
  for (int cy = 0; cy < gh; ++cy)
    for (int cx = 0; cx < gw; ++cx) {
      if (at(cx, cy).n >= hole_below || !may_be_enclosed(cx, cy)) continue;
      samples.clear();
      unsigned sectors = 0;
      double z_min = std::numeric_limits<double>::infinity(), z_max = 0.0;
      for (const Offset& off : enclosing) {
        if (!inside(cx + off.dx, cy + off.dy)) continue;
        const Cell& s = at(cx + off.dx, cy + off.dy);
        if (s.n < o.min_cell_support) continue;
        sectors |= 1u << off.sector;
        samples.push_back({s.u, s.v, s.inv, off.weight * s.n});
        z_min = std::min(z_min, s.z_min);
        z_max = std::max(z_max, s.z_max);
      }
      if (static_cast<unsigned>(std::popcount(sectors)) < min_sectors) continue;
      // Fit in coordinates centred on the hole cell and scaled to about unit spread.
      const int px0 = std::min(cx * c + c / 2, w - 1), py0 = std::min(cy * c + c / 2, h - 1);
      const Eigen::Vector2d centre = rays.normalized(px0, py0);
      double wsum = 0.0, spread = 0.0;
      for (const Sample& s : samples) {
        wsum += s.weight;
        spread += s.weight * ((s.u - centre.x()) * (s.u - centre.x()) + (s.v - centre.y()) * (s.v - centre.y()));
      }
      if (!(wsum > 0.0) || !(spread > 0.0)) continue;
      const double scale = 1.0 / std::sqrt(spread / wsum);
      auto term = [&](double u, double v) { return basis((u - centre.x()) * scale, (v - centre.y()) * scale); };
      const int terms = samples.size() >= kMinQuadricSamples ? 6 : 3;
      Eigen::Matrix<double, kTerms, kTerms> ata = Eigen::Matrix<double, kTerms, kTerms>::Zero();
      Basis atb = Basis::Zero();
      for (const Sample& s : samples) {
        const Basis b = term(s.u, s.v);
        ata.noalias() += s.weight * b * b.transpose();
        atb.noalias() += s.weight * s.inv * b;
      }
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(ata.topLeftCorner(terms, terms));
      if (ldlt.info() != Eigen::Success) continue;
      Basis coef = Basis::Zero();
      coef.head(terms) = ldlt.solve(atb.head(terms));
      if (!coef.allFinite()) continue;
      double r2 = 0.0;
      for (const Sample& s : samples) {
        const double rel = (s.inv - coef.dot(term(s.u, s.v))) / s.inv;
        r2 += s.weight * rel * rel;
      }
      if (!(std::sqrt(r2 / wsum) <= o.max_residual)) continue;

      // One point per unmeasured block x block block of the cell, at the block's centre pixel.
      const double z_lo = z_min / kDepthRangeMargin, z_hi = z_max * kDepthRangeMargin;
      const int x_end = std::min(w, (cx + 1) * c), y_end = std::min(h, (cy + 1) * c);
      for (int by = cy * c; by < y_end; by += block)
        for (int bx = cx * c; bx < x_end; bx += block) {
          bool free = true;
          for (int y = by; free && y < std::min(by + block, h); ++y)
            for (int x = bx; x < std::min(bx + block, w); ++x)
              if (measured[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)]) {
                free = false;
                break;
              }
          const int x = std::min(bx + block / 2, w - 1), y = std::min(by + block / 2, h - 1);
          if (!free || !rays.valid(x, y)) continue;
          if (!excluded.empty() && excluded.at<std::uint8_t>(y, x) != 0) continue;
          const std::size_t i = static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x);
          const Eigen::Vector2d xn = rays.normalized(x, y);
          const double inv = coef.dot(term(xn.x(), xn.y()));
          if (!(inv > 0.0)) continue;
          const double z = 1.0 / inv;
          if (!(z >= z_lo && z <= z_hi)) continue;
          ConsistentPoint f;
          f.pixel = static_cast<std::uint32_t>(i);
          f.depth = static_cast<float>(z);
          f.score_sum = 0.0f;
          f.samples = 1;
          f.views = 0;
          out.push_back(f);
        }
    }
  return out;
}

}  // namespace qdslam
