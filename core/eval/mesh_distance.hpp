// Exact point-to-mesh distance: closest point on a triangle (vertex, edge and face regions) and
// an axis-aligned bounding-box tree over the triangles for nearest-triangle branch and bound.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/geometry/point_cloud.hpp"

namespace qdslam {

// Which feature of triangle (a, b, c) the closest point lies on.
enum class TriangleRegion { kFace, kEdgeAB, kEdgeBC, kEdgeCA, kVertexA, kVertexB, kVertexC };

struct TrianglePoint {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  TriangleRegion region = TriangleRegion::kFace;
};

// Exact closest point of triangle (a, b, c) to p. Degenerate (zero-area) triangles are treated as
// their three edges, so the answer is still the closest point of the set.
TrianglePoint closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                        const Eigen::Vector3d& c);

struct MeshPoint {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();  // closest point on the surface
  double distance = 0.0;
  std::int32_t face = -1;  // index into TriangleMesh::faces
};

// Bounding-volume hierarchy over a mesh's triangles (a copy of the geometry is kept, so the mesh
// may go away). Queries are const and thread-safe.
class MeshDistance {
 public:
  // Throws InputError when the mesh has no faces, a face index is out of range, or a vertex used by
  // a face is not finite.
  explicit MeshDistance(const TriangleMesh& mesh);

  MeshPoint closest(const Eigen::Vector3d& p) const;
  // `hint_face` (e.g. the answer for this point in the previous ICP iteration) gives an initial
  // upper bound that prunes most of the tree; any face index, or -1 for none, is accepted.
  MeshPoint closest(const Eigen::Vector3d& p, std::int32_t hint_face) const;

  // All queries, in parallel (TBB).
  std::vector<MeshPoint> closest_all(const std::vector<Eigen::Vector3d>& points) const;
  // As above, reading hints from and writing answers to `inout` (same size as points, or empty).
  void closest_all(const std::vector<Eigen::Vector3d>& points, std::vector<MeshPoint>& inout) const;

  std::size_t triangle_count() const { return tris_.size(); }

 private:
  // A node is a box plus either a triangle range (count > 0) or the index of the pair holding its
  // two children. Siblings share one 64-byte line, so a step down the tree is one cache miss.
  struct Box {
    float lo[3];  // rounded outwards from the double bounds
    float hi[3];
  };
  struct Ref {
    std::uint32_t index = 0;  // leaf: first triangle slot; inner: pair index
    std::uint32_t count = 0;  // triangles in a leaf, 0 for an inner node
  };
  struct alignas(64) Pair {
    Box box[2];
    Ref ref[2];
  };
  struct Tri {
    Eigen::Vector3d a, b, c;
    std::int32_t face;
  };
  struct Built {
    Box box;
    Ref ref;
  };

  Built build(std::vector<std::uint32_t>& order, const std::vector<Tri>& src,
              const std::vector<Eigen::Vector3d>& centroids, std::uint32_t begin, std::uint32_t end);
  void search(const Eigen::Vector3d& p, double& best_d2, MeshPoint& best) const;

  Box root_box_{};
  Ref root_;
  std::vector<Pair> pairs_;
  std::vector<Tri> tris_;                 // in leaf order
  std::vector<std::uint32_t> face_slot_;  // face index -> slot in tris_
};

// Reference answer by testing every triangle; for tests and tiny meshes.
MeshPoint closest_point_brute_force(const TriangleMesh& mesh, const Eigen::Vector3d& p);

// Throws InputError when the mesh has no faces, a face index is out of range or a used vertex is
// not finite.
void validate_mesh(const TriangleMesh& mesh);

// Length of the diagonal of the axis-aligned box around the vertices used by faces.
double mesh_bbox_diagonal(const TriangleMesh& mesh);

}  // namespace qdslam
