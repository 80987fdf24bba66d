// EpipolarBuckets must return exactly the points a scan of every point accepts, for lines of every
// direction, lines through and far outside the grid, and bands that differ per point.
#include "core/mapping/epipolar_buckets.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace qdslam {
namespace {

std::vector<int> brute_force(const std::vector<EpipolarBuckets::Point>& pts, const Eigen::Vector3d& l) {
  std::vector<int> ids;
  const double n = std::hypot(l.x(), l.y());
  for (const auto& p : pts) {
    const double d = (l.x() * p.u + l.y() * p.v + l.z()) / n;
    if (d * d <= p.band2) ids.push_back(p.index);
  }
  return ids;
}

std::vector<int> bucketed(const EpipolarBuckets& b, const Eigen::Vector3d& l) {
  std::vector<const EpipolarBuckets::Point*> out;
  b.near_line(l, out);
  std::vector<int> ids;
  for (const auto* p : out) ids.push_back(p->index);
  std::sort(ids.begin(), ids.end());
  return ids;
}

TEST(EpipolarBuckets, SameSetAsTestingEveryPoint) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-640, 640), v(-360, 360), level(0, 7);
  std::vector<EpipolarBuckets::Point> pts;
  for (int i = 0; i < 3000; ++i) {
    const double s = std::pow(1.2, std::floor(level(rng)));
    pts.push_back({u(rng), v(rng), 3.84 * s * s, i});
  }
  const EpipolarBuckets buckets(pts);
  ASSERT_EQ(buckets.size(), pts.size());
  std::uniform_real_distribution<double> angle(0, 2 * M_PI), offset(-900, 900);
  std::size_t total = 0;
  for (int k = 0; k < 2000; ++k) {
    const double a = angle(rng);
    // Exactly horizontal and vertical lines too, and some far outside the points.
    const double th = k % 50 == 0 ? 0.0 : k % 50 == 1 ? M_PI / 2 : a;
    const double scale = 1e-3 * (1 + k % 7);  // the line need not be normalised
    const Eigen::Vector3d l(scale * std::cos(th), scale * std::sin(th), scale * (k % 13 == 0 ? 5000.0 : offset(rng)));
    const auto want = brute_force(pts, l);
    EXPECT_EQ(bucketed(buckets, l), want) << "line " << l.transpose();
    total += want.size();
  }
  EXPECT_GT(total, 2000u);  // the lines do hit points: the comparison is not between empty sets
}

TEST(EpipolarBuckets, DegenerateInputGivesNothing) {
  std::vector<const EpipolarBuckets::Point*> out;
  EpipolarBuckets empty({});
  empty.near_line({1, 0, 0}, out);
  EXPECT_TRUE(out.empty());
  EpipolarBuckets one({{5, 5, 4, 0}});
  one.near_line({0, 0, 1}, out);  // not a line
  EXPECT_TRUE(out.empty());
  one.near_line({std::nan(""), 1, 0}, out);
  EXPECT_TRUE(out.empty());
  one.near_line({1, 0, -6}, out);  // u = 6: distance 1, band 2
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0]->index, 0);
}

}  // namespace
}  // namespace qdslam
