// PLY writers (ASCII and binary little-endian) for point clouds and triangle meshes. The whole
// body is built in memory and written with one call, so a million points take milliseconds.
// The reader is in ply_read.cpp.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <string>
#include <string_view>

#include "core/base/error.hpp"
#include "core/io/byte_order.hpp"
#include "core/io/io_util.hpp"
#include "core/io/ply.hpp"

namespace qdslam {

namespace {

using io_detail::store_le;

// Everything the vertex writer needs, for clouds (float positions) and meshes (double positions).
template <class Position>
struct VertexView {
  const std::vector<Position>& positions;
  const std::vector<Eigen::Vector3f>& normals;
  const std::vector<Rgb>& colors;
  const std::vector<ScalarField>& scalars;
};

bool is_reserved_name(std::string_view name) {
  static constexpr std::string_view kReserved[] = {"x",        "y",        "z",        "nx",   "ny",
                                                   "nz",       "normal_x", "normal_y", "normal_z",
                                                   "red",      "green",    "blue",     "r",    "g",
                                                   "b",        "alpha",    "vertex_indices", "vertex_index"};
  for (const auto r : kReserved)
    if (name == r) return true;
  return false;
}

template <class Position>
void validate(const std::string& path, const VertexView<Position>& v, const char* what) {
  const std::size_t n = v.positions.size();
  if (!v.normals.empty() && v.normals.size() != n)
    throw IoError(path + ": cannot write PLY: " + std::to_string(v.normals.size()) + " normals for " +
                  std::to_string(n) + " " + what);
  if (!v.colors.empty() && v.colors.size() != n)
    throw IoError(path + ": cannot write PLY: " + std::to_string(v.colors.size()) + " colours for " +
                  std::to_string(n) + " " + what);
  for (std::size_t s = 0; s < v.scalars.size(); ++s) {
    const ScalarField& f = v.scalars[s];
    if (f.name.empty() || f.name.find_first_of(" \t\r\n") != std::string::npos)
      throw IoError(path + ": cannot write PLY: scalar field name '" + f.name +
                    "' is empty or contains white space");
    if (is_reserved_name(f.name))
      throw IoError(path + ": cannot write PLY: scalar field name '" + f.name +
                    "' clashes with a standard vertex property");
    for (std::size_t t = 0; t < s; ++t)
      if (v.scalars[t].name == f.name)
        throw IoError(path + ": cannot write PLY: two scalar fields are named '" + f.name + "'");
    if (f.values.size() != n)
      throw IoError(path + ": cannot write PLY: scalar field '" + f.name + "' has " +
                    std::to_string(f.values.size()) + " values for " + std::to_string(n) + " " + what);
  }
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = v.positions[i];
    if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z()))
      throw IoError(path + ": cannot write PLY: " + std::string(what) + " " + std::to_string(i) +
                    " has a non-finite coordinate");
  }
}

template <class Position>
std::string make_header(PlyFormat format, const VertexView<Position>& v, std::size_t n_faces, bool with_faces) {
  std::string h = "ply\nformat ";
  h += format == PlyFormat::kAscii ? "ascii" : "binary_little_endian";
  h += " 1.0\ncomment qdslam\nelement vertex " + std::to_string(v.positions.size()) + "\n";
  h += "property float x\nproperty float y\nproperty float z\n";
  if (!v.normals.empty()) h += "property float nx\nproperty float ny\nproperty float nz\n";
  if (!v.colors.empty()) h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  for (const auto& s : v.scalars) h += "property float " + s.name + "\n";
  if (with_faces) {
    h += "element face " + std::to_string(n_faces) + "\n";
    h += "property list uchar int vertex_indices\n";
  }
  h += "end_header\n";
  return h;
}

void append_float(std::string& out, float value) {
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof(buf), value);
  out.append(buf, res.ptr);
}

void append_int(std::string& out, long long value) {
  char buf[24];
  const auto res = std::to_chars(buf, buf + sizeof(buf), value);
  out.append(buf, res.ptr);
}

// Appends the rows [begin, end).
template <class Position>
void vertex_rows_ascii(const VertexView<Position>& v, std::size_t begin, std::size_t end, std::string& out) {
  for (std::size_t i = begin; i < end; ++i) {
    const auto& p = v.positions[i];
    for (int k = 0; k < 3; ++k) {
      if (k) out += ' ';
      append_float(out, static_cast<float>(p[k]));
    }
    if (!v.normals.empty())
      for (int k = 0; k < 3; ++k) {
        out += ' ';
        append_float(out, v.normals[i][k]);
      }
    if (!v.colors.empty())
      for (int k = 0; k < 3; ++k) {
        out += ' ';
        append_int(out, v.colors[i][static_cast<std::size_t>(k)]);
      }
    for (const auto& s : v.scalars) {
      out += ' ';
      append_float(out, s.values[i]);
    }
    out += '\n';
  }
}

template <class Position>
std::size_t vertex_row_bytes(const VertexView<Position>& v) {
  return 12 + (v.normals.empty() ? 0 : 12) + (v.colors.empty() ? 0 : 3) + 4 * v.scalars.size();
}

// Fills (end - begin) rows of vertex_row_bytes() at `out`.
template <class Position>
void vertex_rows_binary(const VertexView<Position>& v, std::size_t begin, std::size_t end, char* out) {
  for (std::size_t i = begin; i < end; ++i) {
    const auto& p = v.positions[i];
    for (int k = 0; k < 3; ++k, out += 4) store_le(out, static_cast<float>(p[k]));
    if (!v.normals.empty())
      for (int k = 0; k < 3; ++k, out += 4) store_le(out, v.normals[i][k]);
    if (!v.colors.empty())
      for (std::size_t k = 0; k < 3; ++k, ++out) *out = static_cast<char>(v.colors[i][k]);
    for (const auto& s : v.scalars) {
      store_le(out, s.values[i]);
      out += 4;
    }
  }
}

// Bodies are streamed in blocks through one buffer: a million points never need a second
// full-size copy of the data in memory.
constexpr std::size_t kBlockRows = 1 << 15;

template <class Position>
void write_vertices(io_detail::OutputFile& out, PlyFormat format, const VertexView<Position>& v, std::string& buf) {
  const std::size_t n = v.positions.size();
  const std::size_t row = vertex_row_bytes(v);
  for (std::size_t begin = 0; begin < n; begin += kBlockRows) {
    const std::size_t end = std::min(n, begin + kBlockRows);
    buf.clear();
    if (format == PlyFormat::kAscii) {
      vertex_rows_ascii(v, begin, end, buf);
    } else {
      buf.resize((end - begin) * row);
      vertex_rows_binary(v, begin, end, buf.data());
    }
    out.write(buf);
  }
}

void write_faces(io_detail::OutputFile& out, PlyFormat format, const std::vector<Eigen::Vector3i>& faces,
                 std::string& buf) {
  for (std::size_t begin = 0; begin < faces.size(); begin += kBlockRows) {
    const std::size_t end = std::min(faces.size(), begin + kBlockRows);
    buf.clear();
    if (format == PlyFormat::kAscii) {
      for (std::size_t f = begin; f < end; ++f) {
        buf += '3';
        for (int k = 0; k < 3; ++k) {
          buf += ' ';
          append_int(buf, faces[f][k]);
        }
        buf += '\n';
      }
    } else {
      buf.resize((end - begin) * 13);
      char* p = buf.data();
      for (std::size_t f = begin; f < end; ++f) {
        *p++ = 3;
        for (int k = 0; k < 3; ++k, p += 4) store_le(p, static_cast<std::int32_t>(faces[f][k]));
      }
    }
    out.write(buf);
  }
}

}  // namespace

void write_ply(const std::string& path, const PointCloud& cloud, PlyFormat format) {
  const VertexView<Eigen::Vector3f> v{cloud.points, cloud.normals, cloud.colors, cloud.scalars};
  validate(path, v, "points");
  io_detail::OutputFile out(path);
  out.write(make_header(format, v, 0, false));
  std::string buf;
  write_vertices(out, format, v, buf);
  out.close();
}

void write_ply(const std::string& path, const TriangleMesh& mesh, PlyFormat format) {
  const VertexView<Eigen::Vector3d> v{mesh.vertices, mesh.normals, mesh.colors, mesh.scalars};
  validate(path, v, "vertices");
  const auto n_vertices = static_cast<long long>(mesh.vertices.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int idx = mesh.faces[f][k];
      if (idx < 0 || idx >= n_vertices)
        throw IoError(path + ": cannot write PLY: face " + std::to_string(f) + " references vertex " +
                      std::to_string(idx) + " but there are " + std::to_string(n_vertices) + " vertices");
    }
  io_detail::OutputFile out(path);
  out.write(make_header(format, v, mesh.faces.size(), true));
  std::string buf;
  write_vertices(out, format, v, buf);
  write_faces(out, format, mesh.faces, buf);
  out.close();
}

}  // namespace qdslam
