// Camera pixel formats the server accepts and their conversion to the 8-bit BGR (or grey) images
// the SLAM stages take. Kept apart from the device code so that the conversions are tested on synthetic
// buffers (no camera exists on a build machine).
//
// YUV formats are decoded as ITU-R BT.601 limited range (Y 16..235, Cb/Cr 16..240), which is what
// UVC cameras and HDMI grabbers deliver for YUYV / UYVY / NV12 in standard definition and what most
// laparoscopy capture cards use; MJPEG is full-range JFIF, decoded by libjpeg (through OpenCV),
// including the Motion-JPEG frames that omit their Huffman tables.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace qdslam::server {

enum class PixelFormat {
  kBgr24,   // B, G, R bytes (V4L2 BGR3, libcamera RGB888)
  kRgb24,   // R, G, B bytes (V4L2 RGB3, libcamera BGR888)
  kBgrx32,  // B, G, R, X bytes (V4L2 XBGR32/BGR32, libcamera XRGB8888)
  kGray8,   // one byte per pixel (V4L2 GREY, libcamera R8)
  kYuyv,    // packed 4:2:2, Y0 U Y1 V
  kUyvy,    // packed 4:2:2, U Y0 V Y1
  kNv12,    // planar 4:2:0: Y plane, then interleaved U V plane at half resolution
  kMjpeg,   // one JPEG image per frame
};

// Config names: bgr24, rgb24, bgrx32, gray8, yuyv, uyvy, nv12, mjpeg.
const char* to_string(PixelFormat f);
// nullopt for a name that is not one of the above (case-insensitive).
std::optional<PixelFormat> parse_pixel_format(const std::string& name);
// The names, comma separated, for error messages.
std::string pixel_format_names();

// V4L2 / libcamera fourcc codes of a format (both use the same four-character codes for the
// formats here except the RGB family, where libcamera follows DRM naming). 0 = none.
std::uint32_t v4l2_code(PixelFormat f);
std::optional<PixelFormat> from_v4l2_code(std::uint32_t fourcc);
std::string fourcc_to_string(std::uint32_t fourcc);

// One plane of a raw frame: `bytes` valid bytes, rows `stride` bytes apart.
struct PlaneView {
  const std::uint8_t* data = nullptr;
  std::size_t stride = 0;
  std::size_t bytes = 0;
};

// Bytes per row of the first plane at the minimum stride (0 for MJPEG).
std::size_t min_stride(PixelFormat f, int width);
// Planes a format has in memory (NV12: 2, when the device hands them out separately or as one
// buffer: a single plane of stride * height * 3 / 2 bytes is accepted too).
int plane_count(PixelFormat f);

// Decodes one frame into a new image of width x height: CV_8UC3 BGR, or CV_8UC1 for kGray8 (the
// SLAM stages take grey images as they are). Throws InputError naming the
// format when the planes are too small for the size, the size is invalid for the format (4:2:2 and
// 4:2:0 need even widths, 4:2:0 even heights), or an MJPEG frame does not decode to width x height.
cv::Mat decode_frame(PixelFormat format, int width, int height, std::span<const PlaneView> planes);

// A raw frame that owns its bytes (copied out of the device buffer so the buffer can go back to
// the driver at once).
struct RawImage {
  PixelFormat format = PixelFormat::kBgr24;
  int width = 0, height = 0;
  std::vector<std::uint8_t> bytes;
  struct Plane {
    std::size_t offset = 0, stride = 0, size = 0;
  };
  std::vector<Plane> planes;
};
cv::Mat decode_frame(const RawImage& raw);

}  // namespace qdslam::server
