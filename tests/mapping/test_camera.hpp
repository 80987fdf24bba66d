// The camera of the mapping tests' synthetic scenes: its intrinsics and poses.
#pragma once

#include <Eigen/Core>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam::test {

// 640x480, focal length 500, principal point at the centre, no distortion.
inline CameraIntrinsics test_intrinsics() {
  CameraIntrinsics k;
  k.width = 640;
  k.height = 480;
  k.fx = k.fy = 500;
  k.cx = 320;
  k.cy = 240;
  return k;
}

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
