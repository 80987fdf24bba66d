// PCD v0.7 (Point Cloud Library) writer and reader, ascii and binary. Colours are PCL's packed
// "rgb" field: 0xAARRGGBB stored in a 4-byte float slot in binary files; in ascii files the
// field is declared TYPE U and written as an integer, as PCL's own writer does, because many
// opaque colours are NaN bit patterns that a decimal float cannot carry.
#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/io/byte_order.hpp"
#include "core/io/io_util.hpp"
#include "core/io/pcd.hpp"

namespace qdslam {

namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw IoError(path + ": invalid PCD: " + what);
}

std::uint32_t pack_rgb(const Rgb& c) {
  return 0xFF000000u | (static_cast<std::uint32_t>(c[0]) << 16) | (static_cast<std::uint32_t>(c[1]) << 8) |
         static_cast<std::uint32_t>(c[2]);
}

Rgb unpack_rgb(std::uint32_t v) {
  return {static_cast<std::uint8_t>((v >> 16) & 0xFF), static_cast<std::uint8_t>((v >> 8) & 0xFF),
          static_cast<std::uint8_t>(v & 0xFF)};
}

void append_float(std::string& out, float v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out.append(buf, r.ptr);
}

bool is_reserved(std::string_view n) {
  return n == "x" || n == "y" || n == "z" || n == "normal_x" || n == "normal_y" || n == "normal_z" || n == "rgb" ||
         n == "rgba" || n == "_";
}

void validate(const std::string& path, const PointCloud& cloud) {
  const std::size_t n = cloud.size();
  const std::string prefix = path + ": cannot write PCD: ";
  if (cloud.has_normals() && cloud.normals.size() != n)
    throw IoError(prefix + std::to_string(cloud.normals.size()) + " normals for " + std::to_string(n) + " points");
  if (cloud.has_colors() && cloud.colors.size() != n)
    throw IoError(prefix + std::to_string(cloud.colors.size()) + " colours for " + std::to_string(n) + " points");
  for (std::size_t s = 0; s < cloud.scalars.size(); ++s) {
    const auto& f = cloud.scalars[s];
    if (f.name.empty() || f.name.find_first_of(" \t\r\n") != std::string::npos || is_reserved(f.name))
      throw IoError(prefix + "scalar field name '" + f.name + "' is empty, contains white space or is reserved");
    for (std::size_t t = 0; t < s; ++t)
      if (cloud.scalars[t].name == f.name) throw IoError(prefix + "two scalar fields are named '" + f.name + "'");
    if (f.values.size() != n)
      throw IoError(prefix + "scalar field '" + f.name + "' has " + std::to_string(f.values.size()) +
                    " values for " + std::to_string(n) + " points");
  }
  for (std::size_t i = 0; i < n; ++i)
    if (!cloud.points[i].allFinite()) throw IoError(prefix + "point " + std::to_string(i) + " is not finite");
}

}  // namespace

void write_pcd(const std::string& path, const PointCloud& cloud, PcdFormat format) {
  validate(path, cloud);
  const bool ascii = format == PcdFormat::kAscii;
  std::string fields = "x y z", sizes = "4 4 4", types = "F F F", counts = "1 1 1";
  auto add = [&](const std::string& name, char type) {
    fields += " " + name;
    sizes += " 4";
    types += std::string(" ") + type;
    counts += " 1";
  };
  if (cloud.has_normals()) {
    add("normal_x", 'F');
    add("normal_y", 'F');
    add("normal_z", 'F');
  }
  if (cloud.has_colors()) add("rgb", ascii ? 'U' : 'F');
  for (const auto& s : cloud.scalars) add(s.name, 'F');

  const std::string n = std::to_string(cloud.size());
  const std::string header = "# .PCD v0.7 - Point Cloud Data file format\nVERSION .7\nFIELDS " + fields +
                             "\nSIZE " + sizes + "\nTYPE " + types + "\nCOUNT " + counts + "\nWIDTH " + n +
                             "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + n + "\nDATA " +
                             (ascii ? "ascii" : "binary") + "\n";
  io_detail::OutputFile out(path);
  out.write(header);
  // Streamed in blocks through one buffer, as the PLY writer does.
  constexpr std::size_t kBlock = 1 << 15;
  const std::size_t row = 12 + (cloud.has_normals() ? 12 : 0) + (cloud.has_colors() ? 4 : 0) + 4 * cloud.scalars.size();
  std::string buf;
  for (std::size_t begin = 0; begin < cloud.size(); begin += kBlock) {
    const std::size_t end = std::min(cloud.size(), begin + kBlock);
    buf.clear();
    if (ascii) {
      for (std::size_t i = begin; i < end; ++i) {
        for (int k = 0; k < 3; ++k) {
          if (k) buf += ' ';
          append_float(buf, cloud.points[i][k]);
        }
        if (cloud.has_normals())
          for (int k = 0; k < 3; ++k) {
            buf += ' ';
            append_float(buf, cloud.normals[i][k]);
          }
        if (cloud.has_colors()) {
          char num[16];
          const auto r = std::to_chars(num, num + sizeof(num), pack_rgb(cloud.colors[i]));
          buf += ' ';
          buf.append(num, r.ptr);
        }
        for (const auto& s : cloud.scalars) {
          buf += ' ';
          append_float(buf, s.values[i]);
        }
        buf += '\n';
      }
    } else {
      buf.resize(row * (end - begin));
      char* p = buf.data();
      for (std::size_t i = begin; i < end; ++i) {
        for (int k = 0; k < 3; ++k, p += 4) io_detail::store_le(p, cloud.points[i][k]);
        if (cloud.has_normals())
          for (int k = 0; k < 3; ++k, p += 4) io_detail::store_le(p, cloud.normals[i][k]);
        if (cloud.has_colors()) {
          io_detail::store_le(p, pack_rgb(cloud.colors[i]));
          p += 4;
        }
        for (const auto& s : cloud.scalars) {
          io_detail::store_le(p, s.values[i]);
          p += 4;
        }
      }
    }
    out.write(buf);
  }
  out.close();
}

namespace {

struct PcdField {
  std::string name;
  int size = 4;
  char type = 'F';
  int count = 1;
  std::size_t offset = 0;  // byte offset in a binary row
};

enum class Role { kSkip, kX, kY, kZ, kNx, kNy, kNz, kRgb, kScalar };

struct PcdHeader {
  std::vector<PcdField> fields;
  std::size_t points = 0;
  std::size_t row_bytes = 0;
  bool binary = false;
  std::size_t data_offset = 0;
  std::size_t header_lines = 0;
};

PcdHeader parse_header(const std::string& path, std::string_view data) {
  PcdHeader h;
  io_detail::LineReader lines(data);
  std::string_view line;
  std::vector<std::string_view> tok;
  long long width = -1, height = -1, points = -1;
  bool have_data = false;
  auto ints = [&](const std::string& key, std::vector<int>& out) {
    out.clear();
    if (tok.size() - 1 != h.fields.size())
      fail(path, "line " + std::to_string(lines.line_number()) + ": " + key + " has " + std::to_string(tok.size() - 1) +
                     " entries but FIELDS has " + std::to_string(h.fields.size()));
    for (std::size_t i = 1; i < tok.size(); ++i) {
      long long v = 0;
      if (!io_detail::parse_int64(tok[i], v) || v < 0 || v > 1 << 20)
        fail(path, "line " + std::to_string(lines.line_number()) + ": bad " + key + " value '" + std::string(tok[i]) + "'");
      out.push_back(static_cast<int>(v));
    }
  };
  std::vector<int> values;
  while (!have_data && lines.next(line)) {
    io_detail::split_ws(line, tok);
    if (tok.empty() || tok[0].front() == '#') continue;
    const std::string key(tok[0]);
    const std::string where = "line " + std::to_string(lines.line_number());
    long long v = 0;
    if (key == "VERSION" || key == "VIEWPOINT") {
      continue;
    } else if (key == "FIELDS" || key == "COLUMNS") {
      h.fields.clear();
      for (std::size_t i = 1; i < tok.size(); ++i) h.fields.push_back({std::string(tok[i])});
    } else if (key == "SIZE") {
      ints(key, values);
      for (std::size_t i = 0; i < values.size(); ++i) h.fields[i].size = values[i];
    } else if (key == "TYPE") {
      if (tok.size() - 1 != h.fields.size()) fail(path, where + ": TYPE and FIELDS differ in length");
      for (std::size_t i = 1; i < tok.size(); ++i) h.fields[i - 1].type = tok[i].front();
    } else if (key == "COUNT") {
      ints(key, values);
      for (std::size_t i = 0; i < values.size(); ++i) h.fields[i].count = values[i];
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      if (tok.size() != 2 || !io_detail::parse_int64(tok[1], v) || v < 0)
        fail(path, where + ": bad " + key + " value");
      (key == "WIDTH" ? width : key == "HEIGHT" ? height : points) = v;
    } else if (key == "DATA") {
      if (tok.size() != 2) fail(path, where + ": expected 'DATA ascii|binary'");
      if (tok[1] == "binary_compressed")
        throw IoError(path + ": binary_compressed PCD files are not supported; convert the file with "
                             "'pcl_convert_pcd_ascii_binary " + path + " out.pcd 1' (binary) first");
      if (tok[1] == "binary") h.binary = true;
      else if (tok[1] != "ascii") fail(path, where + ": unknown DATA type '" + std::string(tok[1]) + "'");
      have_data = true;
    } else {
      fail(path, where + ": unknown header keyword '" + key + "'");
    }
  }
  if (!have_data) fail(path, "no DATA line (truncated or not a PCD file)");
  if (h.fields.empty()) fail(path, "no FIELDS line");
  if (points < 0) points = (width >= 0 ? width : 0) * (height >= 0 ? height : 1);
  if (width >= 0 && width * (height >= 0 ? height : 1) != points)
    fail(path, "WIDTH x HEIGHT = " + std::to_string(width * (height >= 0 ? height : 1)) + " but POINTS = " +
                   std::to_string(points));
  for (auto& f : h.fields) {
    const bool ok = (f.type == 'F' && (f.size == 4 || f.size == 8)) ||
                    ((f.type == 'U' || f.type == 'I') && (f.size == 1 || f.size == 2 || f.size == 4 || f.size == 8));
    if (!ok)
      fail(path, "field '" + f.name + "' has TYPE " + std::string(1, f.type) + " SIZE " + std::to_string(f.size) +
                     " (allowed: F 4|8, U/I 1|2|4|8)");
    f.offset = h.row_bytes;
    h.row_bytes += static_cast<std::size_t>(f.size) * static_cast<std::size_t>(f.count);
  }
  h.points = static_cast<std::size_t>(points);
  h.data_offset = lines.position();
  h.header_lines = lines.line_number();
  return h;
}

double load_number(const char* p, const PcdField& f) {
  switch (f.type) {
    case 'F': return f.size == 4 ? io_detail::load_value<float>(p, false) : io_detail::load_value<double>(p, false);
    case 'U':
      switch (f.size) {
        case 1: return io_detail::load_value<std::uint8_t>(p, false);
        case 2: return io_detail::load_value<std::uint16_t>(p, false);
        case 4: return io_detail::load_value<std::uint32_t>(p, false);
        default: return static_cast<double>(io_detail::load_value<std::uint64_t>(p, false));
      }
    default:
      switch (f.size) {
        case 1: return io_detail::load_value<std::int8_t>(p, false);
        case 2: return io_detail::load_value<std::int16_t>(p, false);
        case 4: return io_detail::load_value<std::int32_t>(p, false);
        default: return static_cast<double>(io_detail::load_value<std::int64_t>(p, false));
      }
  }
}

}  // namespace

PointCloud read_pcd(const std::string& path) {
  const io_detail::MappedFile file(path);
  const std::string_view data = file.view();
  const PcdHeader h = parse_header(path, data);

  std::vector<Role> roles(h.fields.size(), Role::kSkip);
  auto find = [&](std::string_view name) -> int {
    for (std::size_t i = 0; i < h.fields.size(); ++i)
      if (h.fields[i].name == name && h.fields[i].count == 1) return static_cast<int>(i);
    return -1;
  };
  const int ix = find("x"), iy = find("y"), iz = find("z");
  if (ix < 0 || iy < 0 || iz < 0) fail(path, "no x, y, z fields");
  roles[static_cast<std::size_t>(ix)] = Role::kX;
  roles[static_cast<std::size_t>(iy)] = Role::kY;
  roles[static_cast<std::size_t>(iz)] = Role::kZ;
  const int inx = find("normal_x"), iny = find("normal_y"), inz = find("normal_z");
  const bool normals = inx >= 0 && iny >= 0 && inz >= 0;
  if (normals) {
    roles[static_cast<std::size_t>(inx)] = Role::kNx;
    roles[static_cast<std::size_t>(iny)] = Role::kNy;
    roles[static_cast<std::size_t>(inz)] = Role::kNz;
  }
  int irgb = find("rgb");
  if (irgb < 0) irgb = find("rgba");
  const bool colors = irgb >= 0 && h.fields[static_cast<std::size_t>(irgb)].size == 4;
  if (colors) roles[static_cast<std::size_t>(irgb)] = Role::kRgb;

  PointCloud cloud;
  const std::size_t n = h.points;
  std::vector<std::size_t> scalar_of(h.fields.size(), 0);
  for (std::size_t i = 0; i < h.fields.size(); ++i) {
    if (roles[i] != Role::kSkip || h.fields[i].name == "_" || h.fields[i].count != 1) continue;
    roles[i] = Role::kScalar;
    scalar_of[i] = cloud.scalars.size();
    cloud.scalars.push_back({h.fields[i].name, {}});
  }
  // Counts are checked against the data before anything proportional to them is allocated.
  if (h.binary && h.row_bytes * n > data.size() - h.data_offset)
    fail(path, "truncated binary data: " + std::to_string(n) + " points of " + std::to_string(h.row_bytes) +
                   " bytes need " + std::to_string(h.row_bytes * n) + " bytes but " +
                   std::to_string(data.size() - h.data_offset) + " remain");
  if (!h.binary && n > (data.size() - h.data_offset) / 2 + 1)
    fail(path, "POINTS = " + std::to_string(n) + " but the file is too short to hold them");
  cloud.points.resize(n);
  if (normals) cloud.normals.resize(n);
  if (colors) cloud.colors.resize(n);
  for (auto& s : cloud.scalars) s.values.resize(n);

  auto store = [&](std::size_t i, std::size_t fi, double v, std::uint32_t bits) {
    switch (roles[fi]) {
      case Role::kSkip: break;
      case Role::kX: cloud.points[i].x() = static_cast<float>(v); break;
      case Role::kY: cloud.points[i].y() = static_cast<float>(v); break;
      case Role::kZ: cloud.points[i].z() = static_cast<float>(v); break;
      case Role::kNx: cloud.normals[i].x() = static_cast<float>(v); break;
      case Role::kNy: cloud.normals[i].y() = static_cast<float>(v); break;
      case Role::kNz: cloud.normals[i].z() = static_cast<float>(v); break;
      case Role::kRgb: cloud.colors[i] = unpack_rgb(bits); break;
      case Role::kScalar: cloud.scalars[scalar_of[fi]].values[i] = static_cast<float>(v); break;
    }
  };

  if (h.binary) {
    const char* base = data.data() + h.data_offset;
    for (std::size_t i = 0; i < n; ++i) {
      const char* row = base + i * h.row_bytes;
      for (std::size_t fi = 0; fi < h.fields.size(); ++fi) {
        if (roles[fi] == Role::kSkip) continue;
        const char* p = row + h.fields[fi].offset;
        if (roles[fi] == Role::kRgb) store(i, fi, 0.0, io_detail::load_value<std::uint32_t>(p, false));
        else store(i, fi, load_number(p, h.fields[fi]), 0);
      }
    }
  } else {
    std::size_t values_per_line = 0;
    for (const auto& f : h.fields) values_per_line += static_cast<std::size_t>(f.count);
    io_detail::LineReader lines(data, h.data_offset);
    std::string_view line;
    std::vector<std::string_view> tok;
    std::size_t i = 0;
    while (i < n && lines.next(line)) {
      io_detail::split_ws(line, tok);
      if (tok.empty()) continue;
      const std::string where = "line " + std::to_string(h.header_lines + lines.line_number());
      if (tok.size() != values_per_line)
        fail(path, where + " (point " + std::to_string(i) + "): " + std::to_string(tok.size()) + " values, expected " +
                       std::to_string(values_per_line));
      std::size_t t = 0;
      for (std::size_t fi = 0; fi < h.fields.size(); ++fi) {
        const auto& f = h.fields[fi];
        if (roles[fi] != Role::kSkip) {
          double v = 0;
          bool ok = false;
          if (f.type == 'F' && f.size == 4) {
            float x = 0;
            ok = io_detail::parse_float(tok[t], x);
            v = static_cast<double>(x);
          } else {
            ok = io_detail::parse_double(tok[t], v);
          }
          if (!ok) fail(path, where + ": '" + std::string(tok[t]) + "' is not a number");
          std::uint32_t bits = 0;
          if (roles[fi] == Role::kRgb)
            bits = f.type == 'F' ? std::bit_cast<std::uint32_t>(static_cast<float>(v))
                                 : static_cast<std::uint32_t>(static_cast<std::int64_t>(v));
          store(i, fi, v, bits);
        }
        t += static_cast<std::size_t>(f.count);
      }
      ++i;
    }
    if (i != n)
      fail(path, "the header declares " + std::to_string(n) + " points but the data holds " + std::to_string(i));
  }

  // Organised PCL clouds mark missing points with NaN; an unorganised cloud simply omits them.
  std::size_t kept = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!cloud.points[i].allFinite()) continue;
    if (kept != i) {
      cloud.points[kept] = cloud.points[i];
      if (normals) cloud.normals[kept] = cloud.normals[i];
      if (colors) cloud.colors[kept] = cloud.colors[i];
      for (auto& s : cloud.scalars) s.values[kept] = s.values[i];
    }
    ++kept;
  }
  if (kept != n) {
    log().info("{}: dropped {} of {} points with non-finite coordinates", path, n - kept, n);
    cloud.points.resize(kept);
    if (normals) cloud.normals.resize(kept);
    if (colors) cloud.colors.resize(kept);
    for (auto& s : cloud.scalars) s.values.resize(kept);
  }
  return cloud;
}

}  // namespace qdslam
