// PCD (Point Cloud Library format, v0.7) reading and writing: x y z [normal_x normal_y normal_z] [rgb] [scalars].
#pragma once

#include <string>

#include "core/geometry/point_cloud.hpp"

namespace qdslam {

enum class PcdFormat { kAscii, kBinary };

void write_pcd(const std::string& path, const PointCloud& cloud, PcdFormat format = PcdFormat::kBinary);
// Reads ascii and binary PCD (not binary_compressed: that is a clear IoError).
PointCloud read_pcd(const std::string& path);

}  // namespace qdslam
