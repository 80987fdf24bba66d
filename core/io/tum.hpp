// TUM RGB-D trajectory format: one pose per line, "timestamp tx ty tz qx qy qz qw", T_w_c.
// Lines starting with '#' and blank lines are comments.
#pragma once

#include <string>

#include "core/geometry/pose.hpp"

namespace qdslam {

// Throws IoError naming the file and the line number of the first malformed line
// (wrong field count, non-number, non-finite value, zero-norm quaternion).
Trajectory read_tum(const std::string& path);
// Writes with full precision: timestamps %.6f (TUM's microseconds), translations and quaternions
// in the shortest form that reads back bit-exactly.
void write_tum(const std::string& path, const Trajectory& trajectory);

// KITTI odometry poses: 12 numbers per line, row-major 3x4 [R|t] camera-to-world. Timestamps
// are taken from `times` when given (same length), else frame index / 10 Hz.
Trajectory read_kitti_poses(const std::string& path, const std::vector<double>& times = {});

}  // namespace qdslam
