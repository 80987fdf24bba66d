// Small text inputs of the evaluators: landmark correspondences for Horn's initial alignment and
// a 4x4 similarity matrix.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/geometry/pose.hpp"

namespace qdslam {

struct Correspondences {
  std::vector<Eigen::Vector3d> src;  // cloud (reconstruction) coordinates
  std::vector<Eigen::Vector3d> dst;  // mesh (reference) coordinates
};

// One pair per line, "x y z X Y Z" (cloud point, then the same landmark on the mesh); '#' starts a
// comment, blank lines are skipped. Throws IoError naming the file (and line) when it cannot be
// read, a line does not hold exactly six finite numbers, or fewer than 3 pairs are given.
Correspondences read_correspondences(const std::string& path);

// Sixteen numbers, row-major (usually four lines of four), '#' comments allowed: a matrix
// [s·R t; 0 0 0 1] mapping cloud to mesh. Throws IoError naming the file when the count is not 16,
// the bottom row is not 0 0 0 1, or the upper 3x3 is not a positive scale times a rotation (within
// 1e-6 relative); the rotation is re-orthonormalised.
Sim3 read_sim3_matrix(const std::string& path);

// Converts [s·R t; 0 0 0 1]; throws InputError with the same conditions as read_sim3_matrix.
Sim3 sim3_from_matrix(const Eigen::Matrix4d& m);

}  // namespace qdslam
