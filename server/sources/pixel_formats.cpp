// Pixel format names, V4L2 fourccs and the conversions to BGR (see pixel_formats.hpp).
#include "server/sources/pixel_formats.hpp"

#include <linux/videodev2.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"

namespace qdslam::server {
namespace {

struct FormatInfo {
  PixelFormat format;
  const char* name;
  std::uint32_t v4l2;
};

constexpr std::array<FormatInfo, 8> kFormats{{
    {PixelFormat::kBgr24, "bgr24", V4L2_PIX_FMT_BGR24},
    {PixelFormat::kRgb24, "rgb24", V4L2_PIX_FMT_RGB24},
    {PixelFormat::kBgrx32, "bgrx32", V4L2_PIX_FMT_XBGR32},
    {PixelFormat::kGray8, "gray8", V4L2_PIX_FMT_GREY},
    {PixelFormat::kYuyv, "yuyv", V4L2_PIX_FMT_YUYV},
    {PixelFormat::kUyvy, "uyvy", V4L2_PIX_FMT_UYVY},
    {PixelFormat::kNv12, "nv12", V4L2_PIX_FMT_NV12},
    {PixelFormat::kMjpeg, "mjpeg", V4L2_PIX_FMT_MJPEG},
}};

const FormatInfo& info(PixelFormat f) {
  for (const auto& i : kFormats)
    if (i.format == f) return i;
  return kFormats[0];
}

[[noreturn]] void fail(PixelFormat f, int width, int height, const std::string& why) {
  throw InputError(std::string(to_string(f)) + " frame " + std::to_string(width) + "x" + std::to_string(height) + ": " +
                   why);
}

void require_plane(PixelFormat f, int width, int height, const PlaneView& p, std::size_t row_bytes, int rows,
                   const char* which) {
  if (!p.data) fail(f, width, height, std::string(which) + " plane is missing");
  if (p.stride < row_bytes) {
    fail(f, width, height,
         std::string(which) + " plane stride " + std::to_string(p.stride) + " is below the row size " +
             std::to_string(row_bytes));
  }
  const std::size_t need = p.stride * static_cast<std::size_t>(rows - 1) + row_bytes;
  if (p.bytes < need) {
    fail(f, width, height,
         std::string(which) + " plane holds " + std::to_string(p.bytes) + " bytes, " + std::to_string(need) +
             " are needed");
  }
}

// A read-only Mat header over caller memory (cv::Mat has no const-data constructor).
cv::Mat wrap(const PlaneView& p, int rows, int cols, int type) {
  return cv::Mat(rows, cols, type, const_cast<std::uint8_t*>(p.data), p.stride);
}

cv::Mat decode_nv12(int width, int height, std::span<const PlaneView> planes) {
  const auto w = static_cast<std::size_t>(width);
  PlaneView y = planes[0], uv;
  if (planes.size() >= 2) {
    uv = planes[1];
  } else {
    // One buffer: the UV plane follows the Y plane at the same stride (V4L2 single-planar NV12).
    const std::size_t y_bytes = y.stride * static_cast<std::size_t>(height);
    if (y.bytes < y_bytes) {
      fail(PixelFormat::kNv12, width, height,
           "buffer holds " + std::to_string(y.bytes) + " bytes, the Y plane alone needs " + std::to_string(y_bytes));
    }
    uv = {y.data + y_bytes, y.stride, y.bytes - y_bytes};
    y.bytes = y_bytes;
  }
  require_plane(PixelFormat::kNv12, width, height, y, w, height, "Y");
  require_plane(PixelFormat::kNv12, width, height, uv, w, height / 2, "UV");
  // OpenCV wants one contiguous (3/2 h) x w image; copy the rows when the device pads them.
  cv::Mat packed(height + height / 2, width, CV_8UC1);
  wrap(y, height, width, CV_8UC1).copyTo(packed.rowRange(0, height));
  wrap(uv, height / 2, width, CV_8UC1).copyTo(packed.rowRange(height, height + height / 2));
  cv::Mat bgr;
  cv::cvtColor(packed, bgr, cv::COLOR_YUV2BGR_NV12);
  return bgr;
}

cv::Mat decode_mjpeg(int width, int height, const PlaneView& p) {
  if (!p.data || p.bytes < 4) fail(PixelFormat::kMjpeg, width, height, "empty frame");
  if (p.data[0] != 0xFF || p.data[1] != 0xD8) fail(PixelFormat::kMjpeg, width, height, "no JPEG start marker");
  const cv::Mat encoded(1, static_cast<int>(p.bytes), CV_8UC1, const_cast<std::uint8_t*>(p.data));
  cv::Mat bgr;
  try {
    bgr = cv::imdecode(encoded, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    fail(PixelFormat::kMjpeg, width, height, std::string("corrupt JPEG: ") + e.what());
  }
  if (bgr.empty()) fail(PixelFormat::kMjpeg, width, height, "corrupt JPEG (libjpeg could not decode it)");
  if (bgr.cols != width || bgr.rows != height) {
    fail(PixelFormat::kMjpeg, width, height,
         "the JPEG is " + std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows));
  }
  return bgr;
}

}  // namespace

const char* to_string(PixelFormat f) { return info(f).name; }

std::optional<PixelFormat> parse_pixel_format(const std::string& name) {
  std::string n = name;
  std::transform(n.begin(), n.end(), n.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  for (const auto& i : kFormats)
    if (n == i.name) return i.format;
  return std::nullopt;
}

std::string pixel_format_names() {
  std::string s;
  for (const auto& i : kFormats) s += (s.empty() ? "" : ", ") + std::string(i.name);
  return s;
}

std::uint32_t v4l2_code(PixelFormat f) { return info(f).v4l2; }

std::optional<PixelFormat> from_v4l2_code(std::uint32_t fourcc) {
  for (const auto& i : kFormats)
    if (i.v4l2 == fourcc) return i.format;
  // Older drivers report the deprecated BGR32 code and JPEG for what is Motion-JPEG.
  if (fourcc == V4L2_PIX_FMT_BGR32) return PixelFormat::kBgrx32;
  if (fourcc == V4L2_PIX_FMT_JPEG) return PixelFormat::kMjpeg;
  return std::nullopt;
}

std::string fourcc_to_string(std::uint32_t fourcc) {
  std::string s;
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((fourcc >> (8 * i)) & 0xFF);
    s += std::isprint(static_cast<unsigned char>(c)) ? c : '?';
  }
  return s;
}

std::size_t min_stride(PixelFormat f, int width) {
  const auto w = static_cast<std::size_t>(std::max(width, 0));
  switch (f) {
    case PixelFormat::kBgr24:
    case PixelFormat::kRgb24:
      return 3 * w;
    case PixelFormat::kBgrx32:
      return 4 * w;
    case PixelFormat::kYuyv:
    case PixelFormat::kUyvy:
      return 2 * w;
    case PixelFormat::kGray8:
    case PixelFormat::kNv12:
      return w;
    case PixelFormat::kMjpeg:
      return 0;
  }
  return 0;
}

int plane_count(PixelFormat f) { return f == PixelFormat::kNv12 ? 2 : 1; }

cv::Mat decode_frame(PixelFormat format, int width, int height, std::span<const PlaneView> planes) {
  if (width <= 0 || height <= 0) fail(format, width, height, "invalid frame size");
  if (planes.empty()) fail(format, width, height, "no image data");
  const bool subsampled_x =
      format == PixelFormat::kYuyv || format == PixelFormat::kUyvy || format == PixelFormat::kNv12;
  if (subsampled_x && width % 2 != 0) fail(format, width, height, "the width must be even for chroma subsampling");
  if (format == PixelFormat::kNv12 && height % 2 != 0) fail(format, width, height, "the height must be even for 4:2:0");
  if (format == PixelFormat::kMjpeg) return decode_mjpeg(width, height, planes[0]);
  if (format == PixelFormat::kNv12) return decode_nv12(width, height, planes);

  const PlaneView& p = planes[0];
  require_plane(format, width, height, p, min_stride(format, width), height, "image");
  cv::Mat out;
  switch (format) {
    case PixelFormat::kBgr24:
      wrap(p, height, width, CV_8UC3).copyTo(out);
      break;
    case PixelFormat::kRgb24:
      cv::cvtColor(wrap(p, height, width, CV_8UC3), out, cv::COLOR_RGB2BGR);
      break;
    case PixelFormat::kBgrx32:
      cv::cvtColor(wrap(p, height, width, CV_8UC4), out, cv::COLOR_BGRA2BGR);
      break;
    case PixelFormat::kGray8:
      wrap(p, height, width, CV_8UC1).copyTo(out);
      break;
    case PixelFormat::kYuyv:
      cv::cvtColor(wrap(p, height, width, CV_8UC2), out, cv::COLOR_YUV2BGR_YUYV);
      break;
    case PixelFormat::kUyvy:
      cv::cvtColor(wrap(p, height, width, CV_8UC2), out, cv::COLOR_YUV2BGR_UYVY);
      break;
    case PixelFormat::kNv12:
    case PixelFormat::kMjpeg:
      break;  // handled above
  }
  return out;
}

cv::Mat decode_frame(const RawImage& raw) {
  std::vector<PlaneView> views;
  for (const auto& pl : raw.planes) {
    if (pl.offset > raw.bytes.size() || pl.size > raw.bytes.size() - pl.offset) {
      fail(raw.format, raw.width, raw.height,
           "plane layout exceeds the frame's " + std::to_string(raw.bytes.size()) + " bytes");
    }
    views.push_back({raw.bytes.data() + pl.offset, pl.stride, pl.size});
  }
  return decode_frame(raw.format, raw.width, raw.height, views);
}

}  // namespace qdslam::server
