// OpenIGTLink message packing (see igtl_messages.hpp). TRANSFORM, IMAGE, STRING and STATUS go
// through the library's message classes; POLYDATA through its C packer over our own arrays, because
// the C++ PolyData classes hold a vector per point and a list per vertex (a million allocations
// for a million points, where the C packer reads three flat arrays).
#include "server/integrations/igtl_messages.hpp"

#include <igtlImageMessage.h>
#include <igtlStatusMessage.h>
#include <igtlStringMessage.h>
#include <igtlTransformMessage.h>
#include <igtl_header.h>
#include <igtl_polydata.h>
#include <igtl_util.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"

namespace qdslam::server::igtl_wire {
namespace {

// OpenIGTLink time: seconds in the high 32 bits, the fraction of a second (1/2^32) in the low.
void split_stamp(double stamp, unsigned& sec, unsigned& frac) {
  const double s = std::max(0.0, stamp);
  const double whole = std::floor(s);
  sec = static_cast<unsigned>(std::min(whole, 4294967295.0));
  frac = igtl_nanosec_to_frac(static_cast<igtl_uint32>(std::min(999999999.0, (s - whole) * 1e9)));
}

std::string device_name(const std::string& d) { return d.substr(0, IGTL_HEADER_NAME_SIZE); }

Bytes copy_pack(::igtl::MessageBase* m) {
  m->Pack();
  const auto* p = static_cast<const std::uint8_t*>(m->GetPackPointer());
  return std::make_shared<const std::vector<std::uint8_t>>(p, p + m->GetPackSize());
}

void stamp_message(::igtl::MessageBase* m, const std::string& device, double stamp) {
  m->SetDeviceName(device_name(device).c_str());
  unsigned sec = 0, frac = 0;
  split_stamp(stamp, sec, frac);
  m->SetTimeStamp(sec, frac);
}

// A POLYDATA message around the C packer.
Bytes pack_polydata(const std::string& device, double stamp, igtl_polydata_info& info) {
  const igtl_uint64 body = igtl_polydata_get_size(&info, IGTL_TYPE_PREFIX_NONE);
  auto out = std::make_shared<std::vector<std::uint8_t>>(kHeaderBytes + body);
  std::uint8_t* b = out->data() + kHeaderBytes;
  igtl_polydata_pack(&info, b, IGTL_TYPE_PREFIX_NONE);
  igtl_header h{};
  h.version = IGTL_HEADER_VERSION;
  std::strncpy(h.name, "POLYDATA", IGTL_HEADER_TYPE_SIZE);
  const std::string d = device_name(device);
  std::memcpy(h.device_name, d.data(), d.size());
  unsigned sec = 0, frac = 0;
  split_stamp(stamp, sec, frac);
  h.timestamp = (static_cast<igtl_uint64>(sec) << 32) | frac;
  h.body_size = body;
  h.crc = crc64(b, body, 0ULL);
  igtl_header_convert_byte_order(&h);
  std::memcpy(out->data(), &h, kHeaderBytes);
  return out;
}

}  // namespace

Bytes pack_transform(const std::string& device, double stamp, const SE3d& T) {
  auto m = ::igtl::TransformMessage::New();
  stamp_message(m, device, stamp);
  ::igtl::Matrix4x4 M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M[r][c] = static_cast<float>(T.matrix()(r, c));
  m->SetMatrix(M);
  return copy_pack(m);
}

Bytes pack_points(const std::string& device, double stamp, const PointCloud& cloud, std::size_t max_points) {
  const std::size_t n_all = cloud.size();
  const std::size_t stride = max_points && n_all > max_points ? (n_all + max_points - 1) / max_points : 1;
  std::vector<std::size_t> pick;
  pick.reserve(n_all / stride + 1);
  for (std::size_t i = 0; i < n_all; i += stride) pick.push_back(i);
  const auto n = static_cast<igtl_uint32>(pick.size());
  std::vector<igtl_float32> points(3 * static_cast<std::size_t>(n));
  std::vector<igtl_uint32> vertices(2 * static_cast<std::size_t>(n));
  const bool coloured = cloud.colors.size() == n_all && n_all > 0;
  std::vector<igtl_float32> rgb(coloured ? 3 * static_cast<std::size_t>(n) : 0);
  for (igtl_uint32 k = 0; k < n; ++k) {
    const std::size_t i = pick[k];
    for (int a = 0; a < 3; ++a) points[3 * k + a] = cloud.points[i][a];
    vertices[2 * k] = 1;
    vertices[2 * k + 1] = k;
    if (coloured)
      for (int a = 0; a < 3; ++a) rgb[3 * k + a] = static_cast<float>(cloud.colors[i][a]) / 255.0f;
  }
  igtl_polydata_info info{};
  info.header.npoints = n;
  info.header.nvertices = n;
  info.header.size_vertices = static_cast<igtl_uint32>(vertices.size() * sizeof(igtl_uint32));
  info.points = points.data();
  info.vertices = vertices.data();
  // A 3-component scalar, not the RGBA attribute type: the library's packer sizes attributes it
  // does not know (RGBA among them) as 9-component tensors, and VTK shows a float scalar of three
  // components in 0..1 as colours directly.
  char name[] = "RGB";
  igtl_polydata_attribute attribute{IGTL_POLY_ATTR_TYPE_SCALAR, 3, n, name, rgb.data()};
  if (coloured) {
    info.header.nattributes = 1;
    info.attributes = &attribute;
  }
  return pack_polydata(device, stamp, info);
}

Bytes pack_path(const std::string& device, double stamp, const Trajectory& keyframes) {
  const auto n = static_cast<igtl_uint32>(keyframes.size());
  std::vector<igtl_float32> points(3 * static_cast<std::size_t>(n));
  std::vector<igtl_uint32> line(1 + static_cast<std::size_t>(n));
  line[0] = n;
  for (igtl_uint32 k = 0; k < n; ++k) {
    const Eigen::Vector3d p = keyframes[k].T_w_c.translation();
    for (int a = 0; a < 3; ++a) points[3 * k + a] = static_cast<float>(p[a]);
    line[1 + k] = k;
  }
  igtl_polydata_info info{};
  info.header.npoints = n;
  info.points = points.data();
  if (n >= 2) {
    info.header.nlines = 1;
    info.header.size_lines = static_cast<igtl_uint32>(line.size() * sizeof(igtl_uint32));
    info.lines = line.data();
  }
  return pack_polydata(device, stamp, info);
}

Bytes pack_image(const std::string& device, double stamp, const cv::Mat& image, double scale) {
  if (image.empty() || image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3))
    throw InputError("openigtlink image: an 8-bit grey or BGR image is needed");
  cv::Mat img = image;
  if (scale > 0.0 && scale < 1.0) {
    cv::resize(image, img,
               cv::Size(std::max(1, static_cast<int>(std::lround(image.cols * scale))),
                        std::max(1, static_cast<int>(std::lround(image.rows * scale)))),
               0, 0, cv::INTER_AREA);
  }
  if (img.channels() == 3) cv::cvtColor(img, img, cv::COLOR_BGR2RGB);
  if (!img.isContinuous()) img = img.clone();
  auto m = ::igtl::ImageMessage::New();
  stamp_message(m, device, stamp);
  m->SetDimensions(img.cols, img.rows, 1);
  m->SetSpacing(1.0f, 1.0f, 1.0f);
  m->SetScalarTypeToUint8();
  m->SetNumComponents(img.channels());
  m->AllocateScalars();
  std::memcpy(m->GetScalarPointer(), img.data, img.total() * img.elemSize());
  return copy_pack(m);
}

Bytes pack_string(const std::string& device, double stamp, const std::string& text) {
  auto m = ::igtl::StringMessage::New();
  stamp_message(m, device, stamp);
  m->SetEncoding(3);  // US-ASCII, as the standard recommends
  m->SetString(text.c_str());
  return copy_pack(m);
}

Bytes pack_status(const std::string& device, double stamp, int code, const std::string& name, const std::string& text) {
  auto m = ::igtl::StatusMessage::New();
  stamp_message(m, device, stamp);
  m->SetCode(code);
  m->SetSubCode(0);
  m->SetErrorName(name.substr(0, 20).c_str());
  m->SetStatusString(text.c_str());
  return copy_pack(m);
}

HeaderCheck check_header(const std::uint8_t* bytes, std::uint64_t max_body) {
  igtl_header h;
  std::memcpy(&h, bytes, kHeaderBytes);
  igtl_header_convert_byte_order(&h);
  HeaderCheck r;
  if (h.version < 1 || h.version > 3) {
    r.error = "protocol version " + std::to_string(h.version) + " (allowed: 1-3)";
    return r;
  }
  IncomingHeader in;
  in.version = h.version;
  bool ended = false;
  for (char c : h.name) {
    if (c == '\0') {
      ended = true;
    } else if (ended || !(std::isupper(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) ||
                          c == '_')) {
      r.error = "message type is not an OpenIGTLink type name";
      return r;
    } else {
      in.type += c;
    }
  }
  if (in.type.empty()) {
    r.error = "empty message type";
    return r;
  }
  for (char c : h.device_name) {
    if (c == '\0') break;
    if (!std::isprint(static_cast<unsigned char>(c))) {
      r.error = "device name has non-printable bytes";
      return r;
    }
    in.device += c;
  }
  if (h.body_size > max_body) {
    r.error = "body of " + std::to_string(h.body_size) + " bytes (allowed: at most " + std::to_string(max_body) + ")";
    return r;
  }
  in.body_size = h.body_size;
  r.header = in;
  return r;
}

}  // namespace qdslam::server::igtl_wire
