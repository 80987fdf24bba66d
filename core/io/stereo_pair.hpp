// A calibrated stereo image pair from disk (the Hamlyn layout), for densifying a single pair
// (qdslam-densify pair) and for testing the dense matcher against a known baseline.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam {

struct StereoPair {
  cv::Mat left;   // 8-bit BGR or grey
  cv::Mat right;  // same size and type as left
  CameraIntrinsics left_intrinsics;
  CameraIntrinsics right_intrinsics;
  SE3d T_r_l = SE3d::Identity();  // maps left-camera points into the right camera: p_r = T_r_l * p_l
  cv::Mat mask;                   // valid-pixel mask of the left image (8-bit 0/255), empty if none
  std::string left_path, right_path;
};

// Hamlyn layout, in `dir` or `dir/src`: one left and one right PNG (names containing "_L_"/"_R_"
// or "left"/"right"), calib.left.intrinsic.txt, calib.left.distortion.txt, the same for right,
// calib.l2r.4x4 (4x4 left-to-right transform, rotation re-orthonormalised) and optionally a
// PNG whose name contains "mask". Throws IoError naming the missing or malformed file.
StereoPair load_hamlyn_pair(const std::string& dir);

// Reads a 4x4 rigid transform (16 numbers, row-major, last row 0 0 0 1); the rotation is
// projected onto the nearest rotation. Throws IoError naming the file.
SE3d read_rigid_4x4(const std::string& path);

}  // namespace qdslam
