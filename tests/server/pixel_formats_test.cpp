// Pixel conversions on synthetic buffers: known colours encoded the way cameras do (BT.601 limited
// range for YUV, JFIF for MJPEG) must come back as the same BGR within a few grey levels; padded
// rows, separate or joined NV12 planes, and Motion-JPEG without Huffman tables; bad buffers give
// InputError naming the format.
#include "server/sources/pixel_formats.hpp"

#include <gtest/gtest.h>
#include <linux/videodev2.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.hpp"

namespace qdslam::server {
namespace {

struct Yuv {
  std::uint8_t y, u, v;
};

// ITU-R BT.601, limited range (the camera side of the conversion, written out independently).
Yuv to_yuv601(const cv::Vec3b& bgr) {
  const double b = bgr[0], g = bgr[1], r = bgr[2];
  auto clamp8 = [](double x) { return static_cast<std::uint8_t>(std::lround(std::clamp(x, 0.0, 255.0))); };
  return {clamp8(16 + 0.257 * r + 0.504 * g + 0.098 * b), clamp8(128 - 0.148 * r - 0.291 * g + 0.439 * b),
          clamp8(128 + 0.439 * r - 0.368 * g - 0.071 * b)};
}

// Tissue-like and saturated colours; each fills a 2x2-aligned block so chroma subsampling is exact.
const std::vector<cv::Vec3b> kColours{{40, 60, 190},   {90, 120, 220}, {0, 0, 255},     {0, 255, 0},   {255, 0, 0},
                                      {255, 255, 255}, {16, 16, 16},   {128, 128, 128}, {30, 160, 200}};

// A width x height image of 8x8 blocks cycling through kColours.
cv::Mat colour_blocks(int width, int height) {
  cv::Mat img(height, width, CV_8UC3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      img.at<cv::Vec3b>(y, x) = kColours[static_cast<std::size_t>((y / 8) * 7 + x / 8) % kColours.size()];
  return img;
}

std::vector<std::uint8_t> encode_packed422(const cv::Mat& bgr, bool yuyv, std::size_t stride) {
  std::vector<std::uint8_t> buf(stride * static_cast<std::size_t>(bgr.rows), 0xAB);
  for (int y = 0; y < bgr.rows; ++y) {
    std::uint8_t* row = buf.data() + stride * static_cast<std::size_t>(y);
    for (int x = 0; x < bgr.cols; x += 2) {
      const Yuv a = to_yuv601(bgr.at<cv::Vec3b>(y, x)), b = to_yuv601(bgr.at<cv::Vec3b>(y, x + 1));
      const auto u = static_cast<std::uint8_t>((a.u + b.u + 1) / 2), v = static_cast<std::uint8_t>((a.v + b.v + 1) / 2);
      std::uint8_t* p = row + 2 * x;
      if (yuyv) {
        p[0] = a.y, p[1] = u, p[2] = b.y, p[3] = v;
      } else {
        p[0] = u, p[1] = a.y, p[2] = v, p[3] = b.y;
      }
    }
  }
  return buf;
}

// NV12 as one buffer: Y rows then interleaved UV rows, both `stride` bytes apart.
std::vector<std::uint8_t> encode_nv12(const cv::Mat& bgr, std::size_t stride) {
  const auto h = static_cast<std::size_t>(bgr.rows);
  std::vector<std::uint8_t> buf(stride * (h + h / 2), 0xCD);
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x)
      buf[stride * static_cast<std::size_t>(y) + static_cast<std::size_t>(x)] = to_yuv601(bgr.at<cv::Vec3b>(y, x)).y;
  for (int y = 0; y < bgr.rows; y += 2) {
    for (int x = 0; x < bgr.cols; x += 2) {
      int u = 0, v = 0;
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const Yuv c = to_yuv601(bgr.at<cv::Vec3b>(y + dy, x + dx));
          u += c.u;
          v += c.v;
        }
      std::uint8_t* p = buf.data() + stride * (h + static_cast<std::size_t>(y / 2)) + static_cast<std::size_t>(x);
      p[0] = static_cast<std::uint8_t>((u + 2) / 4);
      p[1] = static_cast<std::uint8_t>((v + 2) / 4);
    }
  }
  return buf;
}

// Largest per-channel difference, away from block edges (lossy codecs blur them).
int max_error(const cv::Mat& got, const cv::Mat& want, int margin) {
  EXPECT_EQ(got.type(), CV_8UC3);
  EXPECT_EQ(got.size(), want.size());
  int worst = 0;
  for (int y = 0; y < want.rows; ++y)
    for (int x = 0; x < want.cols; ++x) {
      if (margin && (y % 8 < margin || y % 8 >= 8 - margin || x % 8 < margin || x % 8 >= 8 - margin)) continue;
      const cv::Vec3b a = got.at<cv::Vec3b>(y, x), b = want.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(int(a[c]) - int(b[c])));
    }
  return worst;
}

cv::Mat decode_one(PixelFormat f, int w, int h, const std::vector<std::uint8_t>& buf, std::size_t stride) {
  const PlaneView plane{buf.data(), stride, buf.size()};
  return decode_frame(f, w, h, std::span<const PlaneView>(&plane, 1));
}

TEST(PixelFormats, NamesRoundTripAndV4l2Codes) {
  for (const char* n : {"bgr24", "rgb24", "bgrx32", "gray8", "yuyv", "uyvy", "nv12", "mjpeg"}) {
    const auto f = parse_pixel_format(n);
    ASSERT_TRUE(f) << n;
    EXPECT_STREQ(to_string(*f), n);
    EXPECT_EQ(from_v4l2_code(v4l2_code(*f)), f) << n;
  }
  EXPECT_EQ(parse_pixel_format("YUYV"), PixelFormat::kYuyv);
  EXPECT_FALSE(parse_pixel_format("h264"));
  EXPECT_EQ(fourcc_to_string(v4l2_code(PixelFormat::kYuyv)), "YUYV");
  EXPECT_EQ(fourcc_to_string(v4l2_code(PixelFormat::kMjpeg)), "MJPG");
  // The deprecated / JFIF codes older drivers report.
  EXPECT_EQ(from_v4l2_code(V4L2_PIX_FMT_JPEG), PixelFormat::kMjpeg);
  EXPECT_EQ(from_v4l2_code(V4L2_PIX_FMT_BGR32), PixelFormat::kBgrx32);
  EXPECT_EQ(from_v4l2_code(V4L2_PIX_FMT_H264), std::nullopt);
}

TEST(PixelFormats, YuyvAndUyvyGiveTheKnownColours) {
  const cv::Mat want = colour_blocks(64, 48);
  for (bool yuyv : {true, false}) {
    for (std::size_t stride : {std::size_t{128}, std::size_t{160}}) {  // tight and padded rows
      const auto buf = encode_packed422(want, yuyv, stride);
      const cv::Mat got = decode_one(yuyv ? PixelFormat::kYuyv : PixelFormat::kUyvy, 64, 48, buf, stride);
      EXPECT_LE(max_error(got, want, 0), 3) << (yuyv ? "yuyv" : "uyvy") << " stride " << stride;
    }
  }
}

TEST(PixelFormats, Nv12OneBufferAndTwoPlanes) {
  const cv::Mat want = colour_blocks(64, 48);
  for (std::size_t stride : {std::size_t{64}, std::size_t{96}}) {
    const auto buf = encode_nv12(want, stride);
    EXPECT_LE(max_error(decode_one(PixelFormat::kNv12, 64, 48, buf, stride), want, 0), 3) << "stride " << stride;
    // The same bytes handed out as two planes (libcamera, multi-planar drivers).
    const std::size_t y_bytes = stride * 48;
    const std::array<PlaneView, 2> planes{
        {{buf.data(), stride, y_bytes}, {buf.data() + y_bytes, stride, buf.size() - y_bytes}}};
    EXPECT_LE(max_error(decode_frame(PixelFormat::kNv12, 64, 48, planes), want, 0), 3);
  }
}

TEST(PixelFormats, RgbFamilyAndGreyAreExact) {
  const cv::Mat want = colour_blocks(32, 16);
  std::vector<std::uint8_t> bgr(32 * 16 * 3), rgb(32 * 16 * 3), bgrx(32 * 16 * 4), grey(32 * 16);
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 32; ++x) {
      const cv::Vec3b c = want.at<cv::Vec3b>(y, x);
      const std::size_t i = static_cast<std::size_t>(y * 32 + x);
      for (int k = 0; k < 3; ++k) {
        bgr[3 * i + static_cast<std::size_t>(k)] = c[k];
        rgb[3 * i + static_cast<std::size_t>(k)] = c[2 - k];
        bgrx[4 * i + static_cast<std::size_t>(k)] = c[k];
      }
      bgrx[4 * i + 3] = 0x77;
      grey[i] = c[1];
    }
  EXPECT_EQ(max_error(decode_one(PixelFormat::kBgr24, 32, 16, bgr, 96), want, 0), 0);
  EXPECT_EQ(max_error(decode_one(PixelFormat::kRgb24, 32, 16, rgb, 96), want, 0), 0);
  EXPECT_EQ(max_error(decode_one(PixelFormat::kBgrx32, 32, 16, bgrx, 128), want, 0), 0);
  const cv::Mat g = decode_one(PixelFormat::kGray8, 32, 16, grey, 32);
  ASSERT_EQ(g.type(), CV_8UC1);
  EXPECT_EQ(g.at<std::uint8_t>(9, 17), want.at<cv::Vec3b>(9, 17)[1]);
}

std::vector<std::uint8_t> strip_huffman_tables(const std::vector<std::uint8_t>& jpg) {
  std::vector<std::uint8_t> out{0xFF, 0xD8};
  std::size_t i = 2;
  while (i + 4 <= jpg.size()) {
    const int marker = jpg[i + 1];
    const std::size_t len = (static_cast<std::size_t>(jpg[i + 2]) << 8) | jpg[i + 3];
    if (marker == 0xDA) {  // start of scan: the rest is entropy-coded data
      out.insert(out.end(), jpg.begin() + static_cast<std::ptrdiff_t>(i), jpg.end());
      break;
    }
    if (marker != 0xC4)
      out.insert(out.end(), jpg.begin() + static_cast<std::ptrdiff_t>(i),
                 jpg.begin() + static_cast<std::ptrdiff_t>(i + 2 + len));
    i += 2 + len;
  }
  return out;
}

TEST(PixelFormats, MjpegWithAndWithoutHuffmanTables) {
  const cv::Mat want = colour_blocks(64, 48);
  std::vector<std::uint8_t> jpg;
  ASSERT_TRUE(cv::imencode(".jpg", want, jpg, {cv::IMWRITE_JPEG_QUALITY, 95}));
  // JPEG is lossy and subsamples chroma: compare block interiors.
  EXPECT_LE(max_error(decode_one(PixelFormat::kMjpeg, 64, 48, jpg, 0), want, 2), 12);
  // UVC cameras send Motion-JPEG without DHT segments (the standard tables are implied).
  const auto mjpg = strip_huffman_tables(jpg);
  ASSERT_LT(mjpg.size(), jpg.size());
  EXPECT_LE(max_error(decode_one(PixelFormat::kMjpeg, 64, 48, mjpg, 0), want, 2), 12);
}

TEST(PixelFormats, BadBuffersAreInputErrorsNamingTheFormat) {
  const cv::Mat img = colour_blocks(64, 48);
  const auto yuyv = encode_packed422(img, true, 128);
  auto message = [](auto&& f) {
    try {
      f();
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  // Too short.
  std::vector<std::uint8_t> cut(yuyv.begin(), yuyv.begin() + 1000);
  EXPECT_NE(message([&] { decode_one(PixelFormat::kYuyv, 64, 48, cut, 128); }).find("yuyv"), std::string::npos);
  // Stride below the row size.
  EXPECT_NE(message([&] { decode_one(PixelFormat::kYuyv, 64, 48, yuyv, 100); }).find("stride"), std::string::npos);
  // Odd width for 4:2:2.
  EXPECT_NE(message([&] { decode_one(PixelFormat::kYuyv, 63, 48, yuyv, 128); }).find("even"), std::string::npos);
  // Corrupt and truncated JPEG, and a JPEG of another size.
  std::vector<std::uint8_t> garbage(5000, 0x55);
  EXPECT_NE(message([&] { decode_one(PixelFormat::kMjpeg, 64, 48, garbage, 0); }).find("mjpeg"), std::string::npos);
  std::vector<std::uint8_t> jpg;
  cv::imencode(".jpg", img, jpg);
  std::vector<std::uint8_t> truncated(jpg.begin(), jpg.begin() + 40);
  EXPECT_NE(message([&] { decode_one(PixelFormat::kMjpeg, 64, 48, truncated, 0); }), "no error");
  EXPECT_NE(message([&] { decode_one(PixelFormat::kMjpeg, 32, 48, jpg, 0); }).find("64x48"), std::string::npos);
  // Owned frame whose plane points outside its bytes.
  RawImage raw;
  raw.format = PixelFormat::kYuyv;
  raw.width = 64;
  raw.height = 48;
  raw.bytes = yuyv;
  raw.planes.push_back({100, 128, yuyv.size()});
  EXPECT_NE(message([&] { decode_frame(raw); }).find("exceeds"), std::string::npos);
}

TEST(PixelFormats, OwnedRawImageDecodes) {
  const cv::Mat want = colour_blocks(64, 48);
  RawImage raw;
  raw.format = PixelFormat::kNv12;
  raw.width = 64;
  raw.height = 48;
  raw.bytes = encode_nv12(want, 64);
  raw.planes.push_back({0, 64, raw.bytes.size()});
  EXPECT_LE(max_error(decode_frame(raw), want, 0), 3);
}

}  // namespace
}  // namespace qdslam::server
