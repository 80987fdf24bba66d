// The voxel-hash kNN graph against brute force on surfaces, volumes, clustered clouds with far
// outliers and duplicates; clamping of k, small clouds, bad input, and graph restriction.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "core/base/error.hpp"
#include "core/dense/knn.hpp"

namespace qdslam {
namespace {

using Points = std::vector<Eigen::Vector3f>;

float d2(const Eigen::Vector3f& a, const Eigen::Vector3f& b) {
  const float dx = a.x() - b.x(), dy = a.y() - b.y(), dz = a.z() - b.z();
  return dx * dx + dy * dy + dz * dz;
}

// Row i by brute force: (squared distance, index) ascending, the point itself excluded.
std::vector<std::pair<float, std::uint32_t>> brute_row(const Points& p, std::size_t i, int k) {
  std::vector<std::pair<float, std::uint32_t>> all;
  for (std::size_t j = 0; j < p.size(); ++j)
    if (j != i) all.emplace_back(d2(p[i], p[j]), static_cast<std::uint32_t>(j));
  std::partial_sort(all.begin(), all.begin() + k, all.end());
  all.resize(static_cast<std::size_t>(k));
  return all;
}

// Compares `rows` rows (spread over the cloud) with brute force; returns the number of rows checked.
void expect_exact(const Points& p, const NeighbourGraph& g, int k, std::size_t rows) {
  ASSERT_EQ(g.k, k);
  ASSERT_EQ(g.size(), p.size());
  ASSERT_EQ(g.distances.size(), g.indices.size());
  const std::size_t step = std::max<std::size_t>(1, p.size() / rows);
  int mismatches = 0;
  for (std::size_t i = 0; i < p.size(); i += step) {
    const auto ref = brute_row(p, i, k);
    for (int m = 0; m < k; ++m) {
      const std::size_t at = i * static_cast<std::size_t>(k) + static_cast<std::size_t>(m);
      const std::uint32_t got = g.indices[at];
      ASSERT_NE(got, i) << "row " << i << " holds the point itself";
      // Same distance always; the same index too, since ties go to the lower index.
      if (got != ref[static_cast<std::size_t>(m)].second ||
          std::abs(g.distances[at] - std::sqrt(ref[static_cast<std::size_t>(m)].first)) > 0.0f) {
        if (++mismatches < 5) {
          ADD_FAILURE() << "row " << i << " rank " << m << ": got " << got << " at " << g.distances[at]
                        << ", brute force " << ref[static_cast<std::size_t>(m)].second << " at "
                        << std::sqrt(ref[static_cast<std::size_t>(m)].first);
        }
      }
    }
  }
  EXPECT_EQ(mismatches, 0);
}

Points noisy_surface(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-50.0f, 50.0f);
  std::normal_distribution<float> noise(0.0f, 0.3f);
  Points p;
  for (std::size_t i = 0; i < n; ++i) {
    const float x = u(rng), y = u(rng);
    p.emplace_back(x, y, 80.0f + 10.0f * std::sin(x * 0.05f) * std::cos(y * 0.04f) + noise(rng));
  }
  return p;
}

TEST(Knn, NoisySurfaceMatchesBruteForce) {
  const Points p = noisy_surface(20000, 1);
  expect_exact(p, compute_knn_graph(p, 40), 40, 1500);
  expect_exact(p, compute_knn_graph(p, 7), 7, 1500);
}

TEST(Knn, UniformVolumeMatchesBruteForce) {
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Points p;
  for (int i = 0; i < 6000; ++i) p.emplace_back(u(rng), u(rng), u(rng));
  expect_exact(p, compute_knn_graph(p, 20), 20, 1000);
}

TEST(Knn, DenseClusterWithFarOutliers) {
  // Very uneven density: the far points need the shell search and the full-scan fallback.
  Points p = noisy_surface(8000, 3);
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> far(-2000.0f, 2000.0f);
  for (int i = 0; i < 60; ++i) p.emplace_back(far(rng), far(rng), far(rng));
  for (int i = 0; i < 5; ++i) p.emplace_back(1.0e5f, 1.0e5f + static_cast<float>(i), -1.0e5f);
  const NeighbourGraph g = compute_knn_graph(p, 12);
  expect_exact(p, g, 12, 500);
  for (std::size_t i = 8000; i < p.size(); ++i) {  // every outlier row, exactly
    const auto ref = brute_row(p, i, 12);
    for (int m = 0; m < 12; ++m) EXPECT_EQ(g.indices[i * 12 + static_cast<std::size_t>(m)], ref[static_cast<std::size_t>(m)].second);
  }
}

TEST(Knn, DuplicatesAreNeighboursAtDistanceZeroInIndexOrder) {
  Points p = noisy_surface(3000, 5);
  for (int i = 0; i < 30; ++i) p.push_back(p[100]);  // 31 copies of one point
  const NeighbourGraph g = compute_knn_graph(p, 10);
  expect_exact(p, g, 10, 3030);
  // Row 100: ten copies, lowest indices first (3000, 3001, ...), all at distance 0.
  for (std::size_t m = 0; m < 10; ++m) {
    EXPECT_EQ(g.indices[100 * 10 + m], 3000 + m);
    EXPECT_EQ(g.distances[100 * 10 + m], 0.0f);
  }
}

TEST(Knn, AllPointsIdentical) {
  const Points p(50, Eigen::Vector3f(1, 2, 3));
  const NeighbourGraph g = compute_knn_graph(p, 5);
  expect_exact(p, g, 5, 50);
}

TEST(Knn, KIsClampedToTheCloud) {
  const Points p = noisy_surface(30, 6);
  const NeighbourGraph g = compute_knn_graph(p, 40);
  expect_exact(p, g, 29, 30);
}

TEST(Knn, TinyClouds) {
  EXPECT_EQ(compute_knn_graph(Points{}, 5).k, 0);
  EXPECT_EQ(compute_knn_graph(Points{Eigen::Vector3f(1, 1, 1)}, 5).size(), 0u);
  const NeighbourGraph g = compute_knn_graph(Points{Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(3, 4, 0)}, 5);
  ASSERT_EQ(g.k, 1);
  EXPECT_EQ(g.indices, (std::vector<std::uint32_t>{1, 0}));
  EXPECT_FLOAT_EQ(g.distances[0], 5.0f);
}

TEST(Knn, BadInputIsAnInputError) {
  Points p = noisy_surface(100, 7);
  EXPECT_THROW(compute_knn_graph(p, 0), InputError);
  p[42].y() = std::numeric_limits<float>::quiet_NaN();
  try {
    compute_knn_graph(p, 5);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("42"), std::string::npos) << e.what();
  }
}

TEST(Knn, RestrictedGraphEqualsTheGraphOfTheKeptPoints) {
  Points p = noisy_surface(6000, 8);
  // Remove a dense patch as well as scattered points, so that some rows lose many neighbours
  // and must be searched again.
  std::vector<std::uint8_t> keep(p.size(), 1);
  std::mt19937 rng(9);
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (rng() % 10 == 0) keep[i] = 0;
    if (p[i].x() > 0.0f && p[i].x() < 4.0f) keep[i] = 0;
  }
  Points kept;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (keep[i]) kept.push_back(p[i]);
  const NeighbourGraph full = compute_knn_graph(p, 30);
  const NeighbourGraph restricted = restrict_graph(full, keep, kept, 20);
  expect_exact(kept, restricted, 20, kept.size());
}

TEST(Knn, RestrictChecksSizes) {
  const Points p = noisy_surface(100, 10);
  const NeighbourGraph g = compute_knn_graph(p, 5);
  const std::vector<std::uint8_t> wrong(99, 1);
  EXPECT_THROW(restrict_graph(g, wrong, p, 5), InputError);
  const std::vector<std::uint8_t> keep(100, 1);
  EXPECT_THROW(restrict_graph(g, keep, Points(p.begin(), p.begin() + 50), 5), InputError);
}

}  // namespace
}  // namespace qdslam
