// Point-to-triangle distance and the triangle BVH (see mesh_distance.hpp).
#include "core/eval/mesh_distance.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

constexpr std::uint32_t kLeafSize = 4;
constexpr double kInf = std::numeric_limits<double>::infinity();

Eigen::Vector3d closest_on_segment(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return a + t * ab;
}

TrianglePoint closest_on_degenerate(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& c) {
  const std::array<TrianglePoint, 3> cand{TrianglePoint{closest_on_segment(p, a, b), TriangleRegion::kEdgeAB},
                                          TrianglePoint{closest_on_segment(p, b, c), TriangleRegion::kEdgeBC},
                                          TrianglePoint{closest_on_segment(p, c, a), TriangleRegion::kEdgeCA}};
  return *std::min_element(cand.begin(), cand.end(), [&p](const TrianglePoint& x, const TrianglePoint& y) {
    return (x.point - p).squaredNorm() < (y.point - p).squaredNorm();
  });
}

template <class Box>
double box_distance2(const Eigen::Vector3d& p, const Box& box) {
  double d2 = 0.0;
  for (int k = 0; k < 3; ++k) {
    const double below = static_cast<double>(box.lo[k]) - p[k];
    const double above = p[k] - static_cast<double>(box.hi[k]);
    const double e = std::max(std::max(below, above), 0.0);
    d2 += e * e;
  }
  return d2;
}

float round_down(double v) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) > v) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}

float round_up(double v) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) < v) f = std::nextafter(f, std::numeric_limits<float>::infinity());
  return f;
}

// Indices of the points sorted along a Z-order curve over their bounding box (21 bits per axis).
std::vector<std::uint32_t> morton_order(const std::vector<Eigen::Vector3d>& points) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(kInf);
  Eigen::Vector3d hi = Eigen::Vector3d::Constant(-kInf);
  for (const auto& p : points)
    if (p.allFinite()) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  const Eigen::Vector3d extent = (hi - lo).cwiseMax(1e-300);
  auto spread = [](std::uint64_t v) {  // inserts two zero bits between each of the 21 low bits
    v &= 0x1fffffULL;
    v = (v | v << 32) & 0x1f00000000ffffULL;
    v = (v | v << 16) & 0x1f0000ff0000ffULL;
    v = (v | v << 8) & 0x100f00f00f00f00fULL;
    v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
    v = (v | v << 2) & 0x1249249249249249ULL;
    return v;
  };
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    std::uint64_t code = 0;
    if (points[i].allFinite()) {
      for (int k = 0; k < 3; ++k) {
        const double u = std::clamp((points[i][k] - lo[k]) / extent[k], 0.0, 1.0);
        code |= spread(static_cast<std::uint64_t>(u * 2097151.0)) << k;
      }
    }
    keyed[i] = {code, static_cast<std::uint32_t>(i)};
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<std::uint32_t> order(points.size());
  for (std::size_t i = 0; i < keyed.size(); ++i) order[i] = keyed[i].second;
  return order;
}

}  // namespace

void validate_mesh(const TriangleMesh& mesh) {
  if (mesh.faces.empty()) throw InputError("mesh has no triangles");
  const auto nv = static_cast<int>(mesh.vertices.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int v = mesh.faces[f][k];
      if (v < 0 || v >= nv)
        throw InputError("mesh face " + std::to_string(f) + " uses vertex " + std::to_string(v) + " but the mesh has " +
                         std::to_string(nv) + " vertices");
      if (!mesh.vertices[static_cast<std::size_t>(v)].allFinite())
        throw InputError("mesh vertex " + std::to_string(v) + " is not finite");
    }
  }
}

// Partitions p's projection into Voronoi regions of the triangle's vertices, edges and face using
// dot products of the edge vectors with p − vertex (the barycentric-coordinate formulation in
// Ericson, Real-Time Collision Detection, §5.1.5); no square roots, one division.
TrianglePoint closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                        const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a;
  const Eigen::Vector3d ac = c - a;
  const double area2 = ab.cross(ac).squaredNorm();
  // Below sin²(angle) = 1e-12 the Gram determinant is mostly rounding; such a sliver is within
  // 1e-6 of an edge length of its edges, so the edges give the distance to that accuracy.
  if (!(area2 > 1e-12 * ab.squaredNorm() * ac.squaredNorm())) return closest_on_degenerate(p, a, b, c);

  const Eigen::Vector3d ap = p - a;
  const double d1 = ab.dot(ap);
  const double d2 = ac.dot(ap);
  if (d1 <= 0.0 && d2 <= 0.0) return {a, TriangleRegion::kVertexA};

  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp);
  const double d4 = ac.dot(bp);
  if (d3 >= 0.0 && d4 <= d3) return {b, TriangleRegion::kVertexB};

  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) return {a + (d1 / (d1 - d3)) * ab, TriangleRegion::kEdgeAB};

  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp);
  const double d6 = ac.dot(cp);
  if (d6 >= 0.0 && d5 <= d6) return {c, TriangleRegion::kVertexC};

  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) return {a + (d2 / (d2 - d6)) * ac, TriangleRegion::kEdgeCA};

  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && d4 >= d3 && d5 >= d6) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {b + w * (c - b), TriangleRegion::kEdgeBC};
  }
  const double inv = 1.0 / (va + vb + vc);
  return {a + (vb * inv) * ab + (vc * inv) * ac, TriangleRegion::kFace};
}

MeshDistance::MeshDistance(const TriangleMesh& mesh) {
  validate_mesh(mesh);
  const std::size_t n = mesh.faces.size();
  if (n >= std::numeric_limits<std::uint32_t>::max() / 2) throw InputError("mesh has too many triangles");
  std::vector<Tri> src(n);
  std::vector<Eigen::Vector3d> centroids(n);
  for (std::size_t f = 0; f < n; ++f) {
    const Eigen::Vector3i& face = mesh.faces[f];
    src[f] = {mesh.vertices[static_cast<std::size_t>(face[0])], mesh.vertices[static_cast<std::size_t>(face[1])],
              mesh.vertices[static_cast<std::size_t>(face[2])], static_cast<std::int32_t>(f)};
    centroids[f] = (src[f].a + src[f].b + src[f].c) / 3.0;
  }
  std::vector<std::uint32_t> order(n);
  for (std::uint32_t i = 0; i < n; ++i) order[i] = i;
  pairs_.reserve(n / kLeafSize + 1);
  const Built root = build(order, src, centroids, 0, static_cast<std::uint32_t>(n));
  root_box_ = root.box;
  root_ = root.ref;
  tris_.resize(n);
  face_slot_.resize(n);
  for (std::uint32_t slot = 0; slot < n; ++slot) {
    tris_[slot] = src[order[slot]];
    face_slot_[order[slot]] = slot;
  }
}

// Median split on the longest axis of the centroid box: balanced depth (log2 n/4) and good pruning
// for the fairly uniform triangles of scanned and generated surfaces.
MeshDistance::Built MeshDistance::build(std::vector<std::uint32_t>& order, const std::vector<Tri>& src,
                                        const std::vector<Eigen::Vector3d>& centroids, std::uint32_t begin,
                                        std::uint32_t end) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(kInf);
  Eigen::Vector3d hi = Eigen::Vector3d::Constant(-kInf);
  Eigen::Vector3d clo = lo;
  Eigen::Vector3d chi = hi;
  for (std::uint32_t i = begin; i < end; ++i) {
    const Tri& t = src[order[i]];
    lo = lo.cwiseMin(t.a).cwiseMin(t.b).cwiseMin(t.c);
    hi = hi.cwiseMax(t.a).cwiseMax(t.b).cwiseMax(t.c);
    clo = clo.cwiseMin(centroids[order[i]]);
    chi = chi.cwiseMax(centroids[order[i]]);
  }
  Built out;
  for (int k = 0; k < 3; ++k) {
    out.box.lo[k] = round_down(lo[k]);
    out.box.hi[k] = round_up(hi[k]);
  }
  if (end - begin <= kLeafSize) {
    out.ref = {begin, end - begin};
    return out;
  }
  int axis = 0;
  (chi - clo).maxCoeff(&axis);
  const std::uint32_t mid = begin + (end - begin) / 2;
  std::nth_element(
      order.begin() + begin, order.begin() + mid, order.begin() + end,
      [&centroids, axis](std::uint32_t x, std::uint32_t y) { return centroids[x][axis] < centroids[y][axis]; });
  const auto pair = static_cast<std::uint32_t>(pairs_.size());
  pairs_.emplace_back();
  const Built left = build(order, src, centroids, begin, mid);
  const Built right = build(order, src, centroids, mid, end);
  pairs_[pair].box[0] = left.box;
  pairs_[pair].box[1] = right.box;
  pairs_[pair].ref[0] = left.ref;
  pairs_[pair].ref[1] = right.ref;
  out.ref = {pair, 0};
  return out;
}

MeshPoint MeshDistance::closest(const Eigen::Vector3d& p) const { return closest(p, -1); }

MeshPoint MeshDistance::closest(const Eigen::Vector3d& p, std::int32_t hint_face) const {
  MeshPoint best;
  double best_d2 = kInf;
  if (hint_face >= 0 && static_cast<std::size_t>(hint_face) < face_slot_.size()) {
    const Tri& t = tris_[face_slot_[static_cast<std::size_t>(hint_face)]];
    best.point = closest_point_on_triangle(p, t.a, t.b, t.c).point;
    best.face = t.face;
    best_d2 = (best.point - p).squaredNorm();
  }
  search(p, best_d2, best);
  best.distance = std::sqrt(best_d2);
  return best;
}

void MeshDistance::search(const Eigen::Vector3d& p, double& best_d2, MeshPoint& best) const {
  struct Entry {
    Ref ref;
    double d2;
  };
  std::array<Entry, 128> stack;  // depth is ~log2(n / 4): 128 is far beyond any mesh
  std::size_t top = 0;
  stack[top++] = {root_, box_distance2(p, root_box_)};
  while (top > 0) {
    const Entry e = stack[--top];
    if (e.d2 >= best_d2) continue;
    if (e.ref.count > 0) {
      for (std::uint32_t s = e.ref.index; s < e.ref.index + e.ref.count; ++s) {
        const Tri& t = tris_[s];
        const Eigen::Vector3d q = closest_point_on_triangle(p, t.a, t.b, t.c).point;
        const double d2 = (q - p).squaredNorm();
        if (d2 < best_d2) {
          best_d2 = d2;
          best.point = q;
          best.face = t.face;
        }
      }
      continue;
    }
    const Pair& pair = pairs_[e.ref.index];
    const double d0 = box_distance2(p, pair.box[0]);
    const double d1 = box_distance2(p, pair.box[1]);
    // Push the farther child first so that the nearer one is explored first and tightens the bound.
    const int near = d0 <= d1 ? 0 : 1;
    const double d_near = near == 0 ? d0 : d1;
    const double d_far = near == 0 ? d1 : d0;
    if (d_far < best_d2) stack[top++] = {pair.ref[1 - near], d_far};
    if (d_near < best_d2) stack[top++] = {pair.ref[near], d_near};
  }
}

std::vector<MeshPoint> MeshDistance::closest_all(const std::vector<Eigen::Vector3d>& points) const {
  std::vector<MeshPoint> out;
  closest_all(points, out);
  return out;
}

void MeshDistance::closest_all(const std::vector<Eigen::Vector3d>& points, std::vector<MeshPoint>& inout) const {
  if (points.size() >= std::numeric_limits<std::uint32_t>::max()) throw InputError("too many query points");
  const bool have_hints = inout.size() == points.size();
  if (!have_hints) inout.assign(points.size(), MeshPoint{});
  // Queries in random order miss the cache at almost every tree node (the tree and triangles are
  // ~10 MB for 100k faces), which costs more than the arithmetic; in Morton order consecutive
  // queries walk the same nodes, and without hints the previous answer bounds the next search.
  const std::vector<std::uint32_t> order = morton_order(points);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 256),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      std::int32_t previous = -1;
                      for (std::size_t k = range.begin(); k != range.end(); ++k) {
                        const std::uint32_t i = order[k];
                        MeshPoint& out = inout[i];
                        const std::int32_t hint = have_hints && out.face >= 0 ? out.face : previous;
                        out = closest(points[i], hint);
                        previous = out.face;
                      }
                    });
}

MeshPoint closest_point_brute_force(const TriangleMesh& mesh, const Eigen::Vector3d& p) {
  validate_mesh(mesh);
  MeshPoint best;
  double best_d2 = kInf;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const Eigen::Vector3i& face = mesh.faces[f];
    const Eigen::Vector3d q = closest_point_on_triangle(p, mesh.vertices[static_cast<std::size_t>(face[0])],
                                                        mesh.vertices[static_cast<std::size_t>(face[1])],
                                                        mesh.vertices[static_cast<std::size_t>(face[2])])
                                  .point;
    const double d2 = (q - p).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best = {q, 0.0, static_cast<std::int32_t>(f)};
    }
  }
  best.distance = std::sqrt(best_d2);
  return best;
}

double mesh_bbox_diagonal(const TriangleMesh& mesh) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(kInf);
  Eigen::Vector3d hi = Eigen::Vector3d::Constant(-kInf);
  for (const Eigen::Vector3i& face : mesh.faces)
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d& v = mesh.vertices[static_cast<std::size_t>(face[k])];
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
  return mesh.faces.empty() ? 0.0 : (hi - lo).norm();
}

}  // namespace qdslam
