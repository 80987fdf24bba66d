// Meshes and point sets with known geometry for the evaluator tests.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <random>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam::test {

// Grid over [0, size]² in the plane z = height(x, y), two triangles per cell.
inline TriangleMesh height_field(double size, int cells, const std::function<double(double, double)>& height) {
  TriangleMesh m;
  const double step = size / cells;
  for (int j = 0; j <= cells; ++j)
    for (int i = 0; i <= cells; ++i) m.vertices.emplace_back(i * step, j * step, height(i * step, j * step));
  auto id = [cells](int i, int j) { return j * (cells + 1) + i; };
  for (int j = 0; j < cells; ++j)
    for (int i = 0; i < cells; ++i) {
      m.faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
      m.faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
    }
  return m;
}

inline TriangleMesh flat_plane(double size, int cells) {
  return height_field(size, cells, [](double, double) { return 0.0; });
}

// Smooth surface with bumps at unrelated positions, so no rigid motion or scaling maps it onto itself.
inline TriangleMesh bumpy_surface(double size, int cells) {
  return height_field(size, cells, [size](double x, double y) {
    auto bump = [](double x0, double y0, double dx, double dy, double s) {
      return std::exp(-(dx * dx + dy * dy) / (s * s)) * x0 * y0;
    };
    const double u = x / size, v = y / size;
    return 0.0 + bump(6.0, 1.0, u - 0.3, v - 0.25, 0.18) + bump(3.0, 1.0, u - 0.72, v - 0.6, 0.12) -
           bump(4.0, 1.0, u - 0.4, v - 0.8, 0.1) + 1.5 * u * u + 0.8 * u * v;
  });
}

// Subdivided icosahedron projected onto a sphere of the given radius (convex, all faces outward).
inline TriangleMesh icosphere(double radius, int subdivisions) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  std::vector<Eigen::Vector3i> f = {{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                    {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                                    {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int s = 0; s < subdivisions; ++s) {
    std::vector<Eigen::Vector3i> next;
    auto mid = [&v](int a, int b) {
      v.push_back((v[static_cast<std::size_t>(a)] + v[static_cast<std::size_t>(b)]).normalized());
      return static_cast<int>(v.size() - 1);
    };
    for (const auto& tri : f) {
      const int ab = mid(tri[0], tri[1]), bc = mid(tri[1], tri[2]), ca = mid(tri[2], tri[0]);
      next.emplace_back(tri[0], ab, ca);
      next.emplace_back(tri[1], bc, ab);
      next.emplace_back(tri[2], ca, bc);
      next.emplace_back(ab, bc, ca);
    }
    f = next;  // duplicated edge midpoints do not matter for distance tests
  }
  TriangleMesh m;
  for (const auto& p : v) m.vertices.push_back(radius * p);
  m.faces = f;
  return m;
}

struct SurfaceSample {
  Eigen::Vector3d point;
  Eigen::Vector3d normal;  // unit face normal
};

// Area-uniform random points on a mesh, with the normal of the face they lie on.
inline std::vector<SurfaceSample> sample_surface(const TriangleMesh& m, std::size_t n, unsigned seed) {
  std::vector<double> cum;
  double total = 0.0;
  for (const auto& f : m.faces) {
    total += 0.5 * (m.vertices[f[1]] - m.vertices[f[0]]).cross(m.vertices[f[2]] - m.vertices[f[0]]).norm();
    cum.push_back(total);
  }
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<SurfaceSample> out;
  for (std::size_t i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(std::lower_bound(cum.begin(), cum.end(), u(rng) * total) - cum.begin());
    const auto& f = m.faces[std::min(k, m.faces.size() - 1)];
    const Eigen::Vector3d a = m.vertices[f[0]], b = m.vertices[f[1]], c = m.vertices[f[2]];
    const double r1 = std::sqrt(u(rng)), r2 = u(rng);
    out.push_back({(1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c, (b - a).cross(c - a).normalized()});
  }
  return out;
}

inline PointCloud to_cloud(const std::vector<Eigen::Vector3d>& pts) {
  PointCloud c;
  for (const auto& p : pts) c.points.push_back(p.cast<float>());
  return c;
}

inline Sim3 make_sim3(double s, const Eigen::Vector3d& axis, double angle, const Eigen::Vector3d& t) {
  Sim3 T;
  T.s = s;
  T.R = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  T.t = t;
  return T;
}

}  // namespace qdslam::test
