// PLY reader: a real header parser (ascii, binary little/big endian; any element order; every
// standard property type and its sized alias; list properties with any count/index types) and a
// single-pass body decoder over the whole file in memory. Unknown elements and properties are
// skipped; the vertex element becomes points (+ normals, colours, scalar fields), the face
// element triangles. Every malformation is an IoError naming the file and what is wrong.
#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/io/byte_order.hpp"
#include "core/io/io_util.hpp"
#include "core/io/ply.hpp"

namespace qdslam {

namespace {

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

std::size_t type_size(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8: return 1;
    case PlyType::kInt16:
    case PlyType::kUint16: return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 0;
}

bool is_float_type(PlyType t) { return t == PlyType::kFloat32 || t == PlyType::kFloat64; }

std::optional<PlyType> parse_type(std::string_view s) {
  if (s == "char" || s == "int8") return PlyType::kInt8;
  if (s == "uchar" || s == "uint8") return PlyType::kUint8;
  if (s == "short" || s == "int16") return PlyType::kInt16;
  if (s == "ushort" || s == "uint16") return PlyType::kUint16;
  if (s == "int" || s == "int32") return PlyType::kInt32;
  if (s == "uint" || s == "uint32") return PlyType::kUint32;
  if (s == "float" || s == "float32") return PlyType::kFloat32;
  if (s == "double" || s == "float64") return PlyType::kFloat64;
  return std::nullopt;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;        // item type for lists
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;    // lists only
};

struct PlyElement {
  std::string name;
  std::size_t count = 0;
  std::vector<PlyProperty> properties;

  bool fixed_size() const {
    return std::none_of(properties.begin(), properties.end(), [](const auto& p) { return p.is_list; });
  }
  std::size_t min_row_bytes() const {
    std::size_t n = 0;
    for (const auto& p : properties) n += type_size(p.is_list ? p.count_type : p.type);
    return n;
  }
};

enum class PlyEncoding { kAscii, kBinaryLittle, kBinaryBig };

struct PlyHeader {
  PlyEncoding encoding = PlyEncoding::kAscii;
  std::vector<PlyElement> elements;
  std::size_t data_offset = 0;   // first byte after "end_header\n"
  std::size_t header_lines = 0;  // so that ASCII body errors give file line numbers
};

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw IoError(path + ": invalid PLY: " + what);
}

PlyHeader parse_header(const std::string& path, std::string_view data) {
  PlyHeader h;
  io_detail::LineReader lines(data);
  std::string_view line;
  std::vector<std::string_view> tok;
  if (!lines.next(line) || io_detail::split_ws(line) != std::vector<std::string_view>{"ply"})
    fail(path, "the file does not start with the 'ply' magic line");
  bool have_format = false;
  bool ended = false;
  while (lines.next(line)) {
    const std::string where = "header line " + std::to_string(lines.line_number());
    io_detail::split_ws(line, tok);
    if (tok.empty()) continue;
    const std::string_view key = tok[0];
    if (key == "comment" || key == "obj_info") continue;
    if (key == "end_header") {
      ended = true;
      break;
    }
    if (key == "format") {
      if (tok.size() != 3) fail(path, where + ": expected 'format <encoding> 1.0'");
      if (tok[1] == "ascii") h.encoding = PlyEncoding::kAscii;
      else if (tok[1] == "binary_little_endian") h.encoding = PlyEncoding::kBinaryLittle;
      else if (tok[1] == "binary_big_endian") h.encoding = PlyEncoding::kBinaryBig;
      else fail(path, where + ": unknown format '" + std::string(tok[1]) +
                          "' (allowed: ascii, binary_little_endian, binary_big_endian)");
      if (tok[2] != "1.0" && tok[2] != "1") fail(path, where + ": unsupported version '" + std::string(tok[2]) + "'");
      have_format = true;
    } else if (key == "element") {
      long long count = -1;
      if (tok.size() != 3 || !io_detail::parse_int64(tok[2], count) || count < 0)
        fail(path, where + ": expected 'element <name> <count>' with a non-negative count");
      h.elements.push_back({std::string(tok[1]), static_cast<std::size_t>(count), {}});
    } else if (key == "property") {
      if (h.elements.empty()) fail(path, where + ": property before any element");
      PlyProperty p;
      if (tok.size() == 5 && tok[1] == "list") {
        const auto ct = parse_type(tok[2]);
        const auto it = parse_type(tok[3]);
        if (!ct || !it) fail(path, where + ": unknown list type in '" + std::string(line) + "'");
        if (is_float_type(*ct)) fail(path, where + ": list count type must be an integer type");
        p = {std::string(tok[4]), *it, true, *ct};
      } else if (tok.size() == 3) {
        const auto t = parse_type(tok[1]);
        if (!t) fail(path, where + ": unknown property type '" + std::string(tok[1]) + "'");
        p = {std::string(tok[2]), *t, false, PlyType::kUint8};
      } else {
        fail(path, where + ": expected 'property <type> <name>' or 'property list <count type> <type> <name>'");
      }
      h.elements.back().properties.push_back(std::move(p));
    } else {
      fail(path, where + ": unknown header keyword '" + std::string(key) + "'");
    }
  }
  if (!ended) fail(path, "no 'end_header' line (truncated or not a PLY file)");
  if (!have_format) fail(path, "no 'format' line in the header");
  h.data_offset = lines.position();
  h.header_lines = lines.line_number();
  return h;
}

// --- decoding -------------------------------------------------------------------------------

enum class Action { kSkip, kX, kY, kZ, kNx, kNy, kNz, kR, kG, kB, kScalar, kFaceIndices };

struct PropertyPlan {
  Action action = Action::kSkip;
  std::size_t scalar = 0;     // index into scalars for kScalar
  double color_scale = 1.0;   // float colours are 0..1
};

// What the body decoder fills in; Vec3 is the position type of the result (float for clouds,
// double for meshes) so that positions are decoded straight into their final array.
template <class Vec3>
struct PlyContent {
  std::vector<Vec3> xyz;
  std::vector<Eigen::Vector3f> normals;
  std::vector<Rgb> colors;
  std::vector<ScalarField> scalars;
  bool has_face_element = false;
  std::vector<Eigen::Vector3i> faces;
};

double color_scale_for(PlyType t) {
  switch (t) {
    case PlyType::kFloat32:
    case PlyType::kFloat64: return 255.0;
    case PlyType::kInt16:
    case PlyType::kUint16: return 1.0 / 257.0;
    default: return 1.0;
  }
}

template <class Vec3>
std::vector<PropertyPlan> plan_vertex(const PlyElement& e, PlyContent<Vec3>& c) {
  auto find = [&](std::string_view a, std::string_view b) -> int {
    for (std::size_t i = 0; i < e.properties.size(); ++i)
      if (!e.properties[i].is_list && (e.properties[i].name == a || e.properties[i].name == b))
        return static_cast<int>(i);
    return -1;
  };
  std::vector<PropertyPlan> plan(e.properties.size());
  auto assign3 = [&](int a, int b, int d, Action first) {
    if (a < 0 || b < 0 || d < 0) return false;
    plan[static_cast<std::size_t>(a)].action = first;
    plan[static_cast<std::size_t>(b)].action = static_cast<Action>(static_cast<int>(first) + 1);
    plan[static_cast<std::size_t>(d)].action = static_cast<Action>(static_cast<int>(first) + 2);
    return true;
  };
  if (!assign3(find("x", "x"), find("y", "y"), find("z", "z"), Action::kX)) return {};
  const bool normals = assign3(find("nx", "normal_x"), find("ny", "normal_y"), find("nz", "normal_z"), Action::kNx);
  const int r = find("red", "r"), g = find("green", "g"), b = find("blue", "b");
  const bool colors = assign3(r, g, b, Action::kR);
  if (colors)
    for (const int i : {r, g, b})
      plan[static_cast<std::size_t>(i)].color_scale = color_scale_for(e.properties[static_cast<std::size_t>(i)].type);
  c.xyz.resize(e.count);
  if (normals) c.normals.resize(e.count);
  if (colors) c.colors.resize(e.count);
  for (std::size_t i = 0; i < e.properties.size(); ++i) {
    if (plan[i].action != Action::kSkip || e.properties[i].is_list) continue;
    plan[i].action = Action::kScalar;
    plan[i].scalar = c.scalars.size();
    c.scalars.push_back({e.properties[i].name, std::vector<float>(e.count, 0.0f)});
  }
  return plan;
}

std::uint8_t to_color(double v, double scale) {
  const double s = std::round(v * scale);
  return static_cast<std::uint8_t>(std::clamp(std::isfinite(s) ? s : 0.0, 0.0, 255.0));
}

inline double decode_value(const char* q, PlyType t, bool big) {
  switch (t) {
    case PlyType::kInt8: return static_cast<double>(io_detail::load_value<std::int8_t>(q, big));
    case PlyType::kUint8: return static_cast<double>(io_detail::load_value<std::uint8_t>(q, big));
    case PlyType::kInt16: return static_cast<double>(io_detail::load_value<std::int16_t>(q, big));
    case PlyType::kUint16: return static_cast<double>(io_detail::load_value<std::uint16_t>(q, big));
    case PlyType::kInt32: return static_cast<double>(io_detail::load_value<std::int32_t>(q, big));
    case PlyType::kUint32: return static_cast<double>(io_detail::load_value<std::uint32_t>(q, big));
    case PlyType::kFloat32: return static_cast<double>(io_detail::load_value<float>(q, big));
    case PlyType::kFloat64: return io_detail::load_value<double>(q, big);
  }
  return 0.0;
}

// Stores one decoded scalar property value of vertex `row`.
template <class Vec3>
inline void apply(const PropertyPlan& pp, std::size_t row, double v, PlyContent<Vec3>& c) {
  using S = typename Vec3::Scalar;
  switch (pp.action) {
    case Action::kSkip:
    case Action::kFaceIndices: break;
    case Action::kX: c.xyz[row].x() = static_cast<S>(v); break;
    case Action::kY: c.xyz[row].y() = static_cast<S>(v); break;
    case Action::kZ: c.xyz[row].z() = static_cast<S>(v); break;
    case Action::kNx: c.normals[row].x() = static_cast<float>(v); break;
    case Action::kNy: c.normals[row].y() = static_cast<float>(v); break;
    case Action::kNz: c.normals[row].z() = static_cast<float>(v); break;
    case Action::kR: c.colors[row][0] = to_color(v, pp.color_scale); break;
    case Action::kG: c.colors[row][1] = to_color(v, pp.color_scale); break;
    case Action::kB: c.colors[row][2] = to_color(v, pp.color_scale); break;
    case Action::kScalar: c.scalars[pp.scalar].values[row] = static_cast<float>(v); break;
  }
}

// Row-wise sources of numbers: binary (bounds-checked, any byte order) and ASCII (one row per line).
class BinarySource {
 public:
  BinarySource(const std::string& path, std::string_view data, std::size_t offset, bool big_endian)
      : path_(path), begin_(data.data()), p_(data.data() + offset), end_(data.data() + data.size()),
        big_(big_endian) {}

  void begin_element(const PlyElement& e) {
    element_ = &e;
    // A declared count the remaining bytes cannot possibly hold is reported before any
    // allocation; for elements without lists this check is exact.
    const std::size_t need = e.min_row_bytes();
    if (need > 0 && e.count > static_cast<std::size_t>(end_ - p_) / need)
      fail(path_, "truncated binary data: element '" + e.name + "' declares " + std::to_string(e.count) +
                      " rows of " + (e.fixed_size() ? "" : "at least ") + std::to_string(need) + " bytes but only " +
                      std::to_string(end_ - p_) + " bytes remain");
  }
  void begin_row(std::size_t row) { row_ = row; }
  void end_row() {}
  bool big_endian() const { return big_; }
  // The rows of a list-free element, already bounds-checked by begin_element.
  const char* take_fixed_rows(const PlyElement& e) {
    const char* q = p_;
    p_ += e.count * e.min_row_bytes();
    return q;
  }

  double read(PlyType t) {
    const std::size_t n = type_size(t);
    if (static_cast<std::size_t>(end_ - p_) < n)
      fail(path_, "truncated binary data: the file (" + std::to_string(end_ - begin_) + " bytes) ends inside " +
                      element_->name + " " + std::to_string(row_) + " of " + std::to_string(element_->count));
    const char* q = p_;
    p_ += n;
    return decode_value(q, t, big_);
  }

  void finish() {
    if (p_ != end_)
      log().warn("{}: {} bytes after the last PLY element ignored", path_, static_cast<long long>(end_ - p_));
  }

 private:
  const std::string& path_;
  const char* begin_;
  const char* p_;
  const char* end_;
  bool big_;
  const PlyElement* element_ = nullptr;
  std::size_t row_ = 0;
};

class AsciiSource {
 public:
  AsciiSource(const std::string& path, std::string_view data, const PlyHeader& h)
      : path_(path), lines_(data, h.data_offset), line_offset_(h.header_lines), remaining_(data.size() - h.data_offset) {}

  void begin_element(const PlyElement& e) {
    element_ = &e;
    if (!e.properties.empty() && e.count > remaining_ / 2 + 1)
      fail(path_, "element '" + e.name + "' declares " + std::to_string(e.count) +
                      " rows but the file is too short to hold them (counts do not match the data)");
  }
  void begin_row(std::size_t row) {
    row_ = row;
    next_ = 0;
    if (element_->properties.empty()) return;
    std::string_view line;
    do {
      if (!lines_.next(line))
        fail(path_, "the file ends at " + element_->name + " " + std::to_string(row) + " but the header declares " +
                        std::to_string(element_->count) + " (counts do not match the data)");
      io_detail::split_ws(line, tokens_);
    } while (tokens_.empty());
  }
  void end_row() {
    if (next_ != tokens_.size())
      fail(path_, where() + ": " + std::to_string(tokens_.size()) + " values but the properties of '" +
                      element_->name + "' take " + std::to_string(next_));
  }

  double read(PlyType t) {
    if (next_ >= tokens_.size())
      fail(path_, where() + ": too few values for the properties of '" + element_->name + "'");
    const std::string_view tok = tokens_[next_++];
    double v = 0;
    bool ok = false;
    if (t == PlyType::kFloat32) {
      float f = 0;
      ok = io_detail::parse_float(tok, f);
      v = static_cast<double>(f);
    } else {
      ok = io_detail::parse_double(tok, v);
    }
    if (!ok) fail(path_, where() + ": '" + std::string(tok) + "' is not a number");
    return v;
  }

  void finish() {
    std::string_view line;
    while (lines_.next(line))
      if (!io_detail::split_ws(line).empty())
        fail(path_, "line " + std::to_string(line_offset_ + lines_.line_number()) +
                        ": data after the last element (the header's counts do not match the data)");
  }

 private:
  std::string where() const {
    return "line " + std::to_string(line_offset_ + lines_.line_number()) + " (" + element_->name + " " +
           std::to_string(row_) + ")";
  }

  const std::string& path_;
  io_detail::LineReader lines_;
  std::size_t line_offset_;
  std::size_t remaining_;
  const PlyElement* element_ = nullptr;
  std::size_t row_ = 0;
  std::vector<std::string_view> tokens_;
  std::size_t next_ = 0;
};

long long list_count(const std::string& path, double v, const std::string& element, std::size_t row) {
  if (!(v >= 0) || v != std::floor(v) || v > 1e9)
    fail(path, element + " " + std::to_string(row) + ": invalid list length " + std::to_string(v));
  return static_cast<long long>(v);
}

template <class Source, class Vec3>
void decode_body(const std::string& path, const PlyHeader& h, Source& src, bool want_faces, PlyContent<Vec3>& c) {
  const PlyElement* vertex = nullptr;
  for (const auto& e : h.elements)
    if (e.name == "vertex") vertex = &e;
  const auto n_vertices = static_cast<long long>(vertex ? vertex->count : 0);
  std::vector<int> polygon;
  for (const auto& e : h.elements) {
    src.begin_element(e);
    std::vector<PropertyPlan> plan(e.properties.size());
    if (&e == vertex) {
      plan = plan_vertex(e, c);
      if (plan.empty()) fail(path, "the vertex element has no x, y, z properties");
    } else if (e.name == "face" && want_faces) {
      // A cloud reader walks the face element (lists have no fixed size) without interpreting it.
      c.has_face_element = true;
      for (std::size_t i = 0; i < e.properties.size(); ++i)
        if (e.properties[i].is_list &&
            (e.properties[i].name == "vertex_indices" || e.properties[i].name == "vertex_index"))
          plan[i].action = Action::kFaceIndices;
      if (std::none_of(plan.begin(), plan.end(), [](const auto& p) { return p.action == Action::kFaceIndices; }))
        fail(path, "the face element has no 'vertex_indices' (or 'vertex_index') list property");
      c.faces.reserve(e.count);
    }
    if constexpr (std::is_same_v<Source, BinarySource>) {
      if (e.fixed_size()) {
        // Fast path for list-free binary elements (the usual vertex element): fixed offsets.
        std::vector<std::pair<std::size_t, std::size_t>> active;  // property, byte offset in the row
        std::size_t offset = 0;
        for (std::size_t pi = 0; pi < e.properties.size(); ++pi) {
          if (plan[pi].action != Action::kSkip) active.emplace_back(pi, offset);
          offset += type_size(e.properties[pi].type);
        }
        const char* rows = src.take_fixed_rows(e);
        const bool big = src.big_endian();
        for (std::size_t row = 0; row < e.count; ++row) {
          const char* r = rows + row * offset;
          for (const auto& [pi, off] : active) apply(plan[pi], row, decode_value(r + off, e.properties[pi].type, big), c);
        }
        continue;
      }
    }
    for (std::size_t row = 0; row < e.count; ++row) {
      src.begin_row(row);
      for (std::size_t pi = 0; pi < e.properties.size(); ++pi) {
        const PlyProperty& prop = e.properties[pi];
        if (!prop.is_list) {
          apply(plan[pi], row, src.read(prop.type), c);
          continue;
        }
        const long long n = list_count(path, src.read(prop.count_type), e.name, row);
        if (plan[pi].action != Action::kFaceIndices) {
          for (long long k = 0; k < n; ++k) src.read(prop.type);
          continue;
        }
        polygon.clear();
        for (long long k = 0; k < n; ++k) {
          const double v = src.read(prop.type);
          if (!(v >= 0 && v < static_cast<double>(n_vertices)) || v != std::floor(v))
            fail(path, "face " + std::to_string(row) + " references vertex " +
                           std::to_string(static_cast<long long>(v)) + " but there are " + std::to_string(n_vertices) +
                           " vertices");
          polygon.push_back(static_cast<int>(v));
        }
        if (n < 3) fail(path, "face " + std::to_string(row) + " has " + std::to_string(n) + " vertices (at least 3 needed)");
        for (std::size_t k = 1; k + 1 < polygon.size(); ++k) c.faces.emplace_back(polygon[0], polygon[k], polygon[k + 1]);
      }
      src.end_row();
    }
  }
  src.finish();
  for (std::size_t i = 0; i < c.xyz.size(); ++i)
    if (!c.xyz[i].allFinite()) fail(path, "vertex " + std::to_string(i) + " has a non-finite coordinate");
}

template <class Vec3>
PlyContent<Vec3> read_ply(const std::string& path, bool want_faces) {
  const io_detail::MappedFile file(path);
  const std::string_view data = file.view();
  const PlyHeader h = parse_header(path, data);
  if (std::none_of(h.elements.begin(), h.elements.end(), [](const auto& e) { return e.name == "vertex"; }))
    fail(path, "no 'vertex' element");
  PlyContent<Vec3> c;
  if (h.encoding == PlyEncoding::kAscii) {
    AsciiSource src(path, data, h);
    decode_body(path, h, src, want_faces, c);
  } else {
    BinarySource src(path, data, h.data_offset, h.encoding == PlyEncoding::kBinaryBig);
    decode_body(path, h, src, want_faces, c);
  }
  return c;
}

}  // namespace

PointCloud read_ply_cloud(const std::string& path) {
  PlyContent<Eigen::Vector3f> c = read_ply<Eigen::Vector3f>(path, false);
  PointCloud cloud;
  cloud.points = std::move(c.xyz);
  cloud.normals = std::move(c.normals);
  cloud.colors = std::move(c.colors);
  cloud.scalars = std::move(c.scalars);
  return cloud;
}

TriangleMesh read_ply_mesh(const std::string& path) {
  PlyContent<Eigen::Vector3d> c = read_ply<Eigen::Vector3d>(path, true);
  if (!c.has_face_element) fail(path, "no 'face' element: this is a point cloud, not a mesh");
  TriangleMesh mesh;
  mesh.vertices = std::move(c.xyz);
  mesh.faces = std::move(c.faces);
  mesh.normals = std::move(c.normals);
  mesh.colors = std::move(c.colors);
  mesh.scalars = std::move(c.scalars);
  return mesh;
}

}  // namespace qdslam
