// Point-to-triangle regions against hand-computed answers, and the BVH against brute force.
#include "core/eval/mesh_distance.hpp"

#include <gtest/gtest.h>

#include <random>

#include "core/base/error.hpp"
#include "test_shapes.hpp"

namespace qdslam {
namespace {

struct Case {
  Eigen::Vector3d p;
  Eigen::Vector3d expected;
  TriangleRegion region;
};

// Triangle a=(0,0,0), b=(1,0,0), c=(0,1,0); answers worked out by hand.
const std::vector<Case>& hand_cases() {
  static const std::vector<Case> cases = {
      {{0.2, 0.2, 0.7}, {0.2, 0.2, 0.0}, TriangleRegion::kFace},
      {{0.1, 0.3, -2.0}, {0.1, 0.3, 0.0}, TriangleRegion::kFace},
      {{0.5, -1.0, 0.3}, {0.5, 0.0, 0.0}, TriangleRegion::kEdgeAB},
      {{1.0, 1.0, 0.5}, {0.5, 0.5, 0.0}, TriangleRegion::kEdgeBC},
      {{0.9, 0.4, 0.0}, {0.75, 0.25, 0.0}, TriangleRegion::kEdgeBC},
      {{-1.0, 0.5, 0.0}, {0.0, 0.5, 0.0}, TriangleRegion::kEdgeCA},
      {{-1.0, -1.0, 2.0}, {0.0, 0.0, 0.0}, TriangleRegion::kVertexA},
      {{2.0, -0.5, 0.0}, {1.0, 0.0, 0.0}, TriangleRegion::kVertexB},
      {{-0.5, 2.0, 1.0}, {0.0, 1.0, 0.0}, TriangleRegion::kVertexC},
  };
  return cases;
}

TEST(PointTriangle, HandComputedRegions) {
  const Eigen::Vector3d a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  for (const Case& k : hand_cases()) {
    const TrianglePoint q = closest_point_on_triangle(k.p, a, b, c);
    EXPECT_LT((q.point - k.expected).norm(), 1e-9) << k.p.transpose();
    EXPECT_EQ(q.region, k.region) << k.p.transpose();
  }
  // Distances of a few: edge AB case sqrt(1 + 0.09), vertex A case sqrt(6).
  EXPECT_NEAR((closest_point_on_triangle({0.5, -1.0, 0.3}, a, b, c).point - Eigen::Vector3d(0.5, -1.0, 0.3)).norm(),
              std::sqrt(1.09), 1e-12);
  EXPECT_NEAR((closest_point_on_triangle({-1, -1, 2}, a, b, c).point - Eigen::Vector3d(-1, -1, 2)).norm(),
              std::sqrt(6.0), 1e-12);
}

TEST(PointTriangle, RegionsSurviveARigidMotionAndVertexOrder) {
  const Eigen::Isometry3d T =
      Eigen::Translation3d(5, -3, 2) * Eigen::AngleAxisd(1.2, Eigen::Vector3d(1, 2, 3).normalized());
  const Eigen::Vector3d a = T * Eigen::Vector3d(0, 0, 0), b = T * Eigen::Vector3d(1, 0, 0),
                        c = T * Eigen::Vector3d(0, 1, 0);
  for (const Case& k : hand_cases()) {
    const TrianglePoint q = closest_point_on_triangle(T * k.p, a, b, c);
    EXPECT_LT((q.point - T * k.expected).norm(), 1e-9);
    EXPECT_EQ(q.region, k.region);
    // Cyclic relabelling (b, c, a) gives the same point.
    EXPECT_LT((closest_point_on_triangle(T * k.p, b, c, a).point - T * k.expected).norm(), 1e-9);
  }
}

TEST(PointTriangle, DegenerateTrianglesUseTheirEdges) {
  const Eigen::Vector3d a(0, 0, 0), b(2, 0, 0), c(1, 0, 0);  // collinear
  EXPECT_LT((closest_point_on_triangle({1.5, 1.0, 0.0}, a, b, c).point - Eigen::Vector3d(1.5, 0, 0)).norm(), 1e-12);
  EXPECT_LT((closest_point_on_triangle({3.0, 1.0, 0.0}, a, b, c).point - Eigen::Vector3d(2, 0, 0)).norm(), 1e-12);
  const Eigen::Vector3d p(4, 4, 4);  // all three vertices equal
  EXPECT_LT((closest_point_on_triangle({0, 1, 0}, p, p, p).point - p).norm(), 1e-12);
}

TEST(PointTriangle, NoPointOfTheTriangleIsCloser) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::uniform_real_distribution<double> w(0.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector3d a(u(rng), u(rng), u(rng)), b(u(rng), u(rng), u(rng)), c(u(rng), u(rng), u(rng));
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    const double d = (closest_point_on_triangle(p, a, b, c).point - p).norm();
    for (int s = 0; s < 200; ++s) {
      double r1 = w(rng), r2 = w(rng);
      if (r1 + r2 > 1.0) {
        r1 = 1.0 - r1;
        r2 = 1.0 - r2;
      }
      const Eigen::Vector3d q = a + r1 * (b - a) + r2 * (c - a);
      ASSERT_GE((q - p).norm(), d - 1e-12);
    }
  }
}

TriangleMesh random_soup(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-10.0, 10.0);
  std::uniform_real_distribution<double> small(-1.0, 1.0);
  TriangleMesh m;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d c(u(rng), u(rng), u(rng));
    for (int k = 0; k < 3; ++k) m.vertices.push_back(c + Eigen::Vector3d(small(rng), small(rng), small(rng)));
    const int base = static_cast<int>(3 * i);
    m.faces.emplace_back(base, base + 1, base + 2);
  }
  return m;
}

TEST(MeshDistance, BvhMatchesBruteForce) {
  for (const TriangleMesh& mesh : {random_soup(1500, 1), test::bumpy_surface(20.0, 30), test::icosphere(5.0, 3)}) {
    const MeshDistance bvh(mesh);
    EXPECT_EQ(bvh.triangle_count(), mesh.faces.size());
    std::mt19937 rng(2);
    std::uniform_real_distribution<double> u(-15.0, 25.0);
    std::vector<Eigen::Vector3d> pts(1000);
    for (auto& p : pts) p = Eigen::Vector3d(u(rng), u(rng), u(rng));
    const auto fast = bvh.closest_all(pts);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const MeshPoint slow = closest_point_brute_force(mesh, pts[i]);
      ASSERT_NEAR(fast[i].distance, slow.distance, 1e-12) << i;
      EXPECT_NEAR((fast[i].point - pts[i]).norm(), fast[i].distance, 1e-12);
      // The reported face really holds the point.
      const auto& f = mesh.faces[static_cast<std::size_t>(fast[i].face)];
      EXPECT_NEAR(
          (closest_point_on_triangle(pts[i], mesh.vertices[f[0]], mesh.vertices[f[1]], mesh.vertices[f[2]]).point -
           pts[i])
              .norm(),
          fast[i].distance, 1e-12);
    }
  }
}

TEST(MeshDistance, HintsDoNotChangeTheAnswer) {
  const TriangleMesh mesh = test::bumpy_surface(20.0, 25);
  const MeshDistance bvh(mesh);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-5.0, 25.0);
  std::uniform_int_distribution<int> face(-1, static_cast<int>(mesh.faces.size()) + 5);
  for (int i = 0; i < 500; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    EXPECT_NEAR(bvh.closest(p, face(rng)).distance, bvh.closest(p).distance, 1e-12);
  }
}

TEST(MeshDistance, InvalidMeshesAreInputErrors) {
  TriangleMesh empty;
  EXPECT_THROW(MeshDistance{empty}, InputError);
  TriangleMesh bad = test::flat_plane(1.0, 1);
  bad.faces[0][2] = 17;
  EXPECT_THROW(MeshDistance{bad}, InputError);
  TriangleMesh nan = test::flat_plane(1.0, 1);
  nan.vertices[0].x() = std::nan("");
  EXPECT_THROW(MeshDistance{nan}, InputError);
  EXPECT_NEAR(mesh_bbox_diagonal(test::flat_plane(3.0, 2)), 3.0 * std::sqrt(2.0), 1e-12);
}

}  // namespace
}  // namespace qdslam
