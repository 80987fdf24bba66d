// Reference ray cast for the synth tests: the first hit of a ray with any mesh triangle, found by
// testing every triangle (slow, obviously right; the renderer and Scene::raycast must agree with it).
#pragma once

#include <optional>

#include "core/geometry/point_cloud.hpp"
#include "tools/synth/scene.hpp"

namespace qdslam::synth::testing {

inline std::optional<double> brute_force_raycast(const TriangleMesh& m, const Eigen::Vector3d& o,
                                                 const Eigen::Vector3d& d) {
  std::optional<double> best;
  for (const auto& f : m.faces) {
    const auto t = intersect_triangle(o, d, m.vertices[static_cast<std::size_t>(f[0])],
                                      m.vertices[static_cast<std::size_t>(f[1])],
                                      m.vertices[static_cast<std::size_t>(f[2])]);
    if (t && (!best || *t < *best)) best = t;
  }
  return best;
}

}  // namespace qdslam::synth::testing
