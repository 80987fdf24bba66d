// EpipolarBuckets must return exactly the points a scan of every point accepts, for lines of every
// direction, lines through and far outside the grid, and bands that differ per point; with an
// epipole, for epipoles among the points, beside them, far away and at infinity, and for lines that
// do not pass through it.
#include "core/mapping/epipolar_buckets.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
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

std::vector<EpipolarBuckets::Point> random_points(std::mt19937& rng, int n) {
  std::uniform_real_distribution<double> u(-640, 640), v(-360, 360), level(0, 7);
  std::vector<EpipolarBuckets::Point> pts;
  for (int i = 0; i < n; ++i) {
    const double s = std::pow(1.2, std::floor(level(rng)));
    pts.push_back({u(rng), v(rng), 3.84 * s * s, i});
  }
  return pts;
}

TEST(EpipolarBuckets, WithAnEpipoleSameSetAsTestingEveryPoint) {
  std::mt19937 rng(12);
  auto pts = random_points(rng, 3000);
  // Points on top of and right beside the first epipole (tested for every line).
  pts.push_back({10.0, -20.0, 3.84, 3000});
  pts.push_back({10.5, -20.0, 3.84, 3001});
  pts.push_back({40.0, -20.0, 3.84 * 1.44, 3002});
  struct Case {
    Eigen::Vector3d epipole;  // homogeneous
    bool angular;             // the angular bins are used
  };
  const Case cases[] = {
      {{10.0, -20.0, 1.0}, true},           // among the points (forward motion)
      {{2 * 900.0, 2 * 100.0, 2.0}, true},  // beside them, not normalised
      {{-3e4, 2e4, 1.0}, true},             // far: nearly parallel lines
      {{5e6, -1e6, 1.0}, true},             // farther still, within the precision bound
      {{1e12, 3e11, 1.0}, false},           // beyond it: the grid
      {{0.8, 0.6, 0.0}, false},             // at infinity: the grid
  };
  std::uniform_real_distribution<double> angle(0, 2 * M_PI), offset(-900, 900);
  for (const Case& c : cases) {
    const EpipolarBuckets pencil(pts, c.epipole);
    const EpipolarBuckets grid(pts);
    EXPECT_EQ(pencil.angular(), c.angular) << c.epipole.transpose();
    ASSERT_EQ(pencil.size(), pts.size());
    std::size_t total = 0;
    for (int k = 0; k < 3000; ++k) {
      Eigen::Vector3d l;
      if (k % 10 == 9) {
        // Not through the epipole: answered by a full scan, still exact.
        const double th = angle(rng);
        l = {std::cos(th), std::sin(th), offset(rng)};
      } else if (c.epipole.z() == 0.0) {
        // Lines through a point at infinity: parallel to its direction.
        l = {-c.epipole.y(), c.epipole.x(), offset(rng)};
      } else {
        // Through the epipole and a random point (or a random direction), as E * x gives them.
        const Eigen::Vector3d e = c.epipole / c.epipole.z();
        Eigen::Vector3d q;
        if (k % 3 == 0) {
          const auto& p = pts[static_cast<std::size_t>(k) % pts.size()];
          q = {p.u + offset(rng) * 1e-3, p.v, 1.0};
        } else {
          const double th = k % 100 == 1 ? 0.0 : k % 100 == 2 ? M_PI / 2 : angle(rng);
          q = {e.x() + std::cos(th), e.y() + std::sin(th), 1.0};
        }
        l = e.cross(q) * (1e-3 * (1 + k % 7));
      }
      const auto want = brute_force(pts, l);
      ASSERT_EQ(bucketed(pencil, l), bucketed(grid, l))
          << "epipole " << c.epipole.transpose() << " line " << l.transpose();
      EXPECT_EQ(bucketed(pencil, l), want) << "epipole " << c.epipole.transpose() << " line " << l.transpose();
      total += want.size();
    }
    EXPECT_GT(total, 3000u) << c.epipole.transpose();  // the lines do hit points
  }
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
  EpipolarBuckets none_with_epipole({}, Eigen::Vector3d(0, 0, 1));
  none_with_epipole.near_line({1, 0, 0}, out);
  EXPECT_TRUE(out.empty());
  // The epipole on the point itself: tested for every line through it.
  EpipolarBuckets on_epipole({{5, 5, 4, 0}}, Eigen::Vector3d(5, 5, 1));
  EXPECT_TRUE(on_epipole.angular());
  on_epipole.near_line({1, 1, -10}, out);
  ASSERT_EQ(out.size(), 1u);
  on_epipole.near_line({std::nan(""), 1, 0}, out);
  EXPECT_TRUE(out.empty());
}

}  // namespace
}  // namespace qdslam
