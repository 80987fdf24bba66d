// Visibility-buffer rasteriser for the ground-truth mesh: per raster pixel, the nearest
// front-facing triangle and its inverse depth. Shading happens afterwards per sample by
// intersecting the sample's exact ray with that triangle, which makes interpolation
// perspective-correct and depth exact. Fixed-point edge functions with a tie-breaking rule
// so that shared edges leave neither holes nor double coverage.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/geometry/pose.hpp"
#include "tools/synth/scene.hpp"

namespace qdslam::synth {

// A pinhole raster grid; pixel (i, j) samples the ray through (i, j) (OpenCV pixel centres).
struct RasterCamera {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

struct VisibilityBuffer {
  int width = 0, height = 0;
  std::vector<float> inv_z;         // 1 / z of the nearest surface, 0 where nothing was hit
  std::vector<std::int32_t> face;   // face index into the mesh, -1 where nothing was hit
};

// A mesh vertex in the camera frame and its raster position.
struct CameraVertex {
  float x, y, z;
  float sx, sy;
};

class Rasterizer {
 public:
  static constexpr float kNear = 1.0f;  // mm; triangles reaching closer are dropped

  explicit Rasterizer(const Scene& scene);

  // Transforms the visible part of the mesh into the camera frame and fills `out`. With a
  // deformation set, vertex v is first moved by amount * direction[v].
  void render(const SE3d& T_w_c, const RasterCamera& cam, VisibilityBuffer& out, float amount = 0.0f);

  // Per-vertex displacement per unit of render()'s `amount` (mm), e.g. the breathing wall.
  // The shading keeps reading world_vertices() at rest, so the texture moves with the tissue.
  void set_deformation(std::vector<Eigen::Vector3f> direction);

  // Valid after render() for the vertices of visible blocks.
  const std::vector<CameraVertex>& camera_vertices() const { return cv_; }
  const std::vector<Eigen::Vector3f>& world_vertices() const { return vertices_; }
  // Indices (into scene.blocks()) of the blocks that survived frustum culling.
  const std::vector<int>& visible_blocks() const { return visible_; }

 private:
  void rasterize_band(int y0, int y1, const RasterCamera& cam, VisibilityBuffer& out) const;

  const Scene* scene_;
  std::vector<Eigen::Vector3f> vertices_;  // world, float copy for speed
  std::vector<Eigen::Vector3f> deformation_;
  float deformation_max_ = 0.0f;  // largest |direction|, widens the culling boxes
  std::vector<CameraVertex> cv_;
  std::vector<int> visible_;
  std::vector<float> block_ymin_, block_ymax_;
};

}  // namespace qdslam::synth
