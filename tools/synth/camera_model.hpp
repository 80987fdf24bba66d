// The synthetic laparoscope's intrinsics and OpenCV plumb_bob distortion (k1 k2 p1 p2 k3),
// implemented here so that the renderer maps pixels exactly as the written calibration says.
#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>

#include "core/geometry/camera.hpp"

namespace qdslam::synth {

using Distortion = std::array<double, 5>;

// Square pixels, horizontal field of view hfov_deg, principal point at the image centre
// (OpenCV pixel-centre convention) plus a small fixed offset, as real optics have.
CameraIntrinsics make_intrinsics(int width, int height, double hfov_deg, const Distortion& dist = {0, 0, 0, 0, 0});

// Undistorted normalised (x/z, y/z) -> distorted normalised coordinates (OpenCV's model).
Eigen::Vector2d distort_normalized(const Distortion& k, const Eigen::Vector2d& xn);
Eigen::Matrix2d distort_normalized_jacobian(const Distortion& k, const Eigen::Vector2d& xn);
// Newton inverse of distort_normalized; nullopt when it does not converge or the map folds
// over (non-positive Jacobian determinant) at the solution.
std::optional<Eigen::Vector2d> undistort_normalized(const Distortion& k, const Eigen::Vector2d& xd);

// Camera point -> pixel through the full model; nullopt when z <= 0.
std::optional<Eigen::Vector2d> project_point(const CameraIntrinsics& k, const Eigen::Vector3d& p_c);

}  // namespace qdslam::synth
