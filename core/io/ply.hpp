// PLY reading and writing (ASCII and binary little-endian), with normals, colours and scalar
// fields, so that clouds and meshes open in MeshLab, CloudCompare, Open3D and PCL.
#pragma once

#include <string>

#include "core/geometry/point_cloud.hpp"

namespace qdslam {

enum class PlyFormat { kAscii, kBinary };

// Writes x y z [nx ny nz] [red green blue] [scalar fields as float]. Throws IoError naming the file.
void write_ply(const std::string& path, const PointCloud& cloud, PlyFormat format = PlyFormat::kBinary);
// Writes vertices (with optional normals/colours/scalars) and triangular faces.
void write_ply(const std::string& path, const TriangleMesh& mesh, PlyFormat format = PlyFormat::kBinary);

// Reads the vertex element of any PLY (ascii, binary little/big endian; any numeric property types);
// faces, if present, are ignored. Throws IoError naming the file and what is wrong.
PointCloud read_ply_cloud(const std::string& path);
// Reads vertices and faces; polygons with more than 3 vertices are fan-triangulated.
// A file without faces is an IoError.
TriangleMesh read_ply_mesh(const std::string& path);

}  // namespace qdslam
