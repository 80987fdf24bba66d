// The synthetic abdominal cavity: an analytic heightfield (organ lobes merged by a smooth
// maximum, walls rising at the edges) and its ground-truth triangle mesh on a regular grid.
// World frame: x, y horizontal, z up, millimetres. The mesh IS the ground truth: the
// renderer rasterises exactly these triangles, and surface.ply is written from them.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/geometry/point_cloud.hpp"

namespace qdslam::synth {

// Tissue kinds the texture colours differently. kPeritoneum is the floor between the organs
// and the cavity walls.
enum class Tissue : int { kPeritoneum = 0, kLiver, kGallbladder, kStomach, kBowel };
inline constexpr int kTissueCount = 5;

struct SceneOptions {
  std::uint64_t seed = 1;
  double spacing_mm = 0.5;   // grid spacing of the ground-truth mesh
  double size_x_mm = 220.0;  // extent of the cavity floor
  double size_y_mm = 180.0;
};

// One organ lobe: h = height * exp(-0.5 * q^power), q the elliptic radius in its own frame.
struct Lobe {
  Tissue tissue = Tissue::kPeritoneum;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double radius_x = 10.0, radius_y = 10.0;  // mm
  double angle = 0.0;                       // rad, orientation of radius_x
  double height = 10.0;                     // mm
  double power = 2.0;                       // 2 = Gaussian, > 2 flatter dome and steeper flanks
  double cos_angle = 1.0, sin_angle = 0.0;  // cached from angle
};

// A block of grid cells: faces [face_begin, face_end) and their bounding box, for culling.
struct MeshBlock {
  int face_begin = 0;
  int face_end = 0;
  int cell_i0 = 0, cell_j0 = 0;  // first cell; the block's vertices are i0..i1, j0..j1 inclusive
  int cell_i1 = 0, cell_j1 = 0;  // one past the last cell
  Eigen::AlignedBox3d box;
};

class Scene {
 public:
  explicit Scene(const SceneOptions& options);

  const SceneOptions& options() const { return options_; }
  const std::vector<Lobe>& lobes() const { return lobes_; }

  // The analytic surface z = height(x, y) the mesh samples, and its analytic gradient.
  double height(double x, double y) const;
  Eigen::Vector2d gradient(double x, double y) const;
  Eigen::Vector3d normal(double x, double y) const;  // unit, pointing up (out of the tissue)
  // How much each tissue kind owns the point (softmax over the lobes and the floor, walls
  // counted as peritoneum); sums to 1.
  std::array<float, kTissueCount> tissue_weights(double x, double y) const;
  // 0 on the floor, rising to 1 on the cavity walls.
  double wall_weight(double x, double y) const;

  // Ground-truth mesh: vertex (i, j) = index j * grid_nx() + i at (x_min + i*s, y_min + j*s).
  const TriangleMesh& mesh() const { return mesh_; }
  const std::vector<MeshBlock>& blocks() const { return blocks_; }
  int grid_nx() const { return nx_; }
  int grid_ny() const { return ny_; }
  double x_min() const { return x0_; }
  double y_min() const { return y0_; }
  double x_max() const { return x0_ + (nx_ - 1) * spacing_; }
  double y_max() const { return y0_ + (ny_ - 1) * spacing_; }
  double spacing() const { return spacing_; }
  double max_height() const { return z_max_; }

  // Exact first intersection of o + t d (t > 0) with the mesh triangles (grid traversal of
  // the heightfield); returns t in units of |d|.
  std::optional<double> raycast(const Eigen::Vector3d& o, const Eigen::Vector3d& d) const;

 private:
  void make_lobes();
  void build_mesh();
  double smooth_max_terms(double x, double y, double* weights, Eigen::Vector2d* grad) const;
  // Height (organs + walls) and optionally its gradient, in one pass.
  double height_and_gradient(double x, double y, Eigen::Vector2d* grad) const;
  bool hit_cell(int i, int j, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double& t) const;

  SceneOptions options_;
  std::vector<Lobe> lobes_;
  double spacing_ = 0.5;
  double x0_ = 0, y0_ = 0;
  int nx_ = 0, ny_ = 0;
  double z_max_ = 0;
  TriangleMesh mesh_;
  std::vector<MeshBlock> blocks_;
};

// Möller-Trumbore ray/triangle test, edges inclusive. Returns t (units of |d|) or nullopt.
std::optional<double> intersect_triangle(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                                         const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                         const Eigen::Vector3d& c);

}  // namespace qdslam::synth
