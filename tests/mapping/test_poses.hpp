// Camera poses for the mapping tests' synthetic scenes.
#pragma once

#include <Eigen/Core>

#include "core/geometry/pose.hpp"

namespace qdslam::test {

// T_w_c of a camera at `centre` looking at `target`, its x axis horizontal (perpendicular to the
// world's y axis).
inline SE3d look_at(const Eigen::Vector3d& centre, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z).normalized();
  SE3d T = SE3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = z.cross(x);
  T.linear().col(2) = z;
  T.translation() = centre;
  return T;
}

}  // namespace qdslam::test
