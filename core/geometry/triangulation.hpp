// Two-view triangulation and the checks a new point must pass (depth, parallax, reprojection).
#pragma once

#include <Eigen/Core>
#include <optional>

#include "core/geometry/pose.hpp"

namespace qdslam {

// Linear (DLT) triangulation from two views. T_a_w, T_b_w map world to camera; xa, xb are undistorted
// normalised image coordinates. nullopt when the solution is at infinity or not finite.
std::optional<Eigen::Vector3d> triangulate_dlt(const SE3d& T_a_w, const SE3d& T_b_w, const Eigen::Vector2d& xa,
                                               const Eigen::Vector2d& xb);

// Angle (radians) at p_w between the rays to the two camera centres.
double parallax_angle(const Eigen::Vector3d& p_w, const Eigen::Vector3d& center_a, const Eigen::Vector3d& center_b);

// Squared reprojection error in pixels of p_w in the camera T_c_w against normalised xn (fx, fy scale it).
double reprojection_error2(const SE3d& T_c_w, const Eigen::Vector3d& p_w, const Eigen::Vector2d& xn, double fx,
                           double fy);

}  // namespace qdslam
