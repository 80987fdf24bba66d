// Point clouds and triangle meshes as plain data, shared by io, eval, dense and transport.
// Units are those of the producer (millimetres for the synthetic scene and laparoscopy).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace qdslam {

using Rgb = std::array<std::uint8_t, 3>;

// A named per-point (or per-vertex) float attribute, e.g. "confidence" or "views".
struct ScalarField {
  std::string name;
  std::vector<float> values;
};

// Optional arrays are either empty or exactly points.size() long.
struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Vector3f> normals;
  std::vector<Rgb> colors;
  std::vector<ScalarField> scalars;

  std::size_t size() const { return points.size(); }
  bool empty() const { return points.empty(); }
  bool has_normals() const { return !normals.empty(); }
  bool has_colors() const { return !colors.empty(); }
  const ScalarField* scalar(const std::string& name) const {
    for (const auto& s : scalars)
      if (s.name == name) return &s;
    return nullptr;
  }
};

struct TriangleMesh {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<Eigen::Vector3i> faces;  // indices into vertices, counter-clockwise = front
  std::vector<Eigen::Vector3f> normals;  // per vertex, optional
  std::vector<Rgb> colors;               // per vertex, optional
  std::vector<ScalarField> scalars;      // per vertex, optional (e.g. "views": frames that saw it)

  const ScalarField* scalar(const std::string& name) const {
    for (const auto& s : scalars)
      if (s.name == name) return &s;
    return nullptr;
  }
};

}  // namespace qdslam
