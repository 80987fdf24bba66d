// The PNG fast path against OpenCV's decoder: every filter type, grey / RGB / RGBA, the variants it
// leaves to OpenCV, and damaged files named in the error.
#include "core/io/png_decode.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <libdeflate.h>

#include <cstdint>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <vector>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

using testing::HasSubstr;
using Bytes = std::vector<std::uint8_t>;

void put32(Bytes& b, std::uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) b.push_back(static_cast<std::uint8_t>(v >> s));
}

void chunk(Bytes& png, const char* type, const Bytes& data) {
  put32(png, static_cast<std::uint32_t>(data.size()));
  const std::size_t start = png.size();
  png.insert(png.end(), type, type + 4);
  png.insert(png.end(), data.begin(), data.end());
  put32(png, libdeflate_crc32(0, png.data() + start, data.size() + 4));
}

int paeth(int a, int b, int c) {
  const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

struct PngSpec {
  int width = 37, height = 23, colour = 2, depth = 8, interlace = 0;
  bool trns = false;
};

// A PNG written here, independently of OpenCV: row y uses filter y % 5 (None, Sub, Up, Average,
// Paeth), so every filter is decoded. `pixels` holds the samples in the file's order (RGB(A)).
Bytes make_png(const PngSpec& s, const Bytes& pixels) {
  const int channels = s.colour == 0 ? 1 : s.colour == 2 ? 3 : s.colour == 6 ? 4 : s.colour == 4 ? 2 : 1;
  const std::size_t row = static_cast<std::size_t>(s.width * channels), bpp = static_cast<std::size_t>(channels);
  Bytes raw;
  for (int y = 0; y < s.height; ++y) {
    const int filter = y % 5;
    raw.push_back(static_cast<std::uint8_t>(filter));
    const std::uint8_t* cur = pixels.data() + static_cast<std::size_t>(y) * row;
    const std::uint8_t* up = y > 0 ? cur - row : nullptr;
    for (std::size_t i = 0; i < row; ++i) {
      const int a = i >= bpp ? cur[i - bpp] : 0, b = up ? up[i] : 0, c = up && i >= bpp ? up[i - bpp] : 0;
      const int pred = filter == 0 ? 0 : filter == 1 ? a : filter == 2 ? b : filter == 3 ? (a + b) / 2 : paeth(a, b, c);
      raw.push_back(static_cast<std::uint8_t>(cur[i] - pred));
    }
  }
  libdeflate_compressor* z = libdeflate_alloc_compressor(6);
  Bytes packed(libdeflate_zlib_compress_bound(z, raw.size()));
  packed.resize(libdeflate_zlib_compress(z, raw.data(), raw.size(), packed.data(), packed.size()));
  libdeflate_free_compressor(z);
  Bytes png{0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  Bytes ihdr;
  put32(ihdr, static_cast<std::uint32_t>(s.width));
  put32(ihdr, static_cast<std::uint32_t>(s.height));
  ihdr.insert(ihdr.end(), {static_cast<std::uint8_t>(s.depth), static_cast<std::uint8_t>(s.colour), 0, 0,
                           static_cast<std::uint8_t>(s.interlace)});
  chunk(png, "IHDR", ihdr);
  chunk(png, "tEXt", Bytes{'C', 'o', 'm', 'm', 'e', 'n', 't', 0, 'q', 'd'});
  if (s.trns) chunk(png, "tRNS", Bytes{0, 0, 0, 0, 0, 0});
  // The stream split over two IDAT chunks, as encoders do.
  const std::size_t half = packed.size() / 2;
  chunk(png, "IDAT", Bytes(packed.begin(), packed.begin() + static_cast<std::ptrdiff_t>(half)));
  chunk(png, "IDAT", Bytes(packed.begin() + static_cast<std::ptrdiff_t>(half), packed.end()));
  chunk(png, "IEND", {});
  return png;
}

Bytes random_pixels(const PngSpec& s, int channels, unsigned seed) {
  std::mt19937 rng(seed);
  Bytes p(static_cast<std::size_t>(s.width * s.height * channels));
  // Smooth ramps with noise, so that the filters' predictions are exercised with carries.
  for (std::size_t i = 0; i < p.size(); ++i) p[i] = static_cast<std::uint8_t>((i * 7) % 251 + rng() % 40);
  return p;
}

std::string error_of(const Bytes& png) {
  try {
    decode_png(png, "frame_0007.png");
  } catch (const IoError& e) {
    return e.what();
  }
  return "";
}

TEST(PngDecode, EveryFilterAndFormatDecodesAsOpenCvDoes) {
  for (const auto& [colour, channels] : std::vector<std::pair<int, int>>{{0, 1}, {2, 3}, {6, 4}}) {
    for (const auto& [w, h] : std::vector<std::pair<int, int>>{{37, 23}, {1, 7}, {64, 5}}) {
      PngSpec s;
      s.colour = colour;
      s.width = w;
      s.height = h;
      const Bytes png = make_png(s, random_pixels(s, channels, static_cast<unsigned>(w * 31 + colour)));
      const cv::Mat ours = decode_png(png, "test.png");
      const cv::Mat theirs = cv::imdecode(png, cv::IMREAD_UNCHANGED);
      ASSERT_FALSE(ours.empty()) << "colour type " << colour;
      ASSERT_EQ(ours.type(), theirs.type()) << "colour type " << colour;
      ASSERT_EQ(ours.size(), theirs.size());
      EXPECT_EQ(cv::norm(ours, theirs, cv::NORM_INF), 0.0) << "colour type " << colour << ", " << w << "x" << h;
    }
  }
}

TEST(PngDecode, OpenCvsOwnFilesDecodeAsItReadsThem) {
  std::mt19937 rng(5);
  cv::Mat bgr(90, 121, CV_8UC3), grey(90, 121, CV_8UC1), bgra(90, 121, CV_8UC4);
  cv::randu(bgr, 0, 256);
  cv::randu(grey, 0, 256);
  cv::randu(bgra, 0, 256);
  for (const cv::Mat& img : {bgr, grey, bgra}) {
    for (int level : {0, 3, 9}) {
      std::vector<std::uint8_t> png;
      ASSERT_TRUE(cv::imencode(".png", img, png, {cv::IMWRITE_PNG_COMPRESSION, level}));
      const cv::Mat ours = decode_png(png, "x.png");
      ASSERT_FALSE(ours.empty());
      EXPECT_EQ(cv::norm(ours, img, cv::NORM_INF), 0.0) << img.channels() << " channels, level " << level;
    }
  }
}

TEST(PngDecode, VariantsItDoesNotHandleAreLeftToOpenCv) {
  PngSpec palette;
  palette.colour = 3;
  EXPECT_TRUE(decode_png(make_png(palette, random_pixels(palette, 1, 1)), "p.png").empty());
  PngSpec grey_alpha;
  grey_alpha.colour = 4;
  EXPECT_TRUE(decode_png(make_png(grey_alpha, random_pixels(grey_alpha, 2, 2)), "ga.png").empty());
  PngSpec interlaced;
  interlaced.interlace = 1;
  EXPECT_TRUE(decode_png(make_png(interlaced, random_pixels(interlaced, 3, 3)), "i.png").empty());
  PngSpec transparent;
  transparent.trns = true;
  EXPECT_TRUE(decode_png(make_png(transparent, random_pixels(transparent, 3, 4)), "t.png").empty());
  cv::Mat deep(10, 10, CV_16UC1, cv::Scalar(40000));
  std::vector<std::uint8_t> png16;
  ASSERT_TRUE(cv::imencode(".png", deep, png16));
  EXPECT_TRUE(decode_png(png16, "d.png").empty());
  const Bytes jpeg_start{0xff, 0xd8, 0xff, 0xe0, 0, 0x10, 'J', 'F', 'I', 'F'};
  EXPECT_TRUE(decode_png(jpeg_start, "not_a.png").empty());
}

TEST(PngDecode, DamagedFilesAreErrorsNamingTheFileAndTheFault) {
  PngSpec s;
  const Bytes good = make_png(s, random_pixels(s, 3, 9));
  ASSERT_FALSE(decode_png(good, "ok.png").empty());

  Bytes truncated(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(good.size() / 2));
  EXPECT_THAT(error_of(truncated), HasSubstr("frame_0007.png"));
  EXPECT_THAT(error_of(truncated), HasSubstr("past the end"));

  Bytes bad_crc = good;
  bad_crc[bad_crc.size() - 20] ^= 0x5a;  // inside the last IDAT chunk's data
  EXPECT_THAT(error_of(bad_crc), HasSubstr("CRC of chunk 'IDAT'"));

  // An ancillary chunk's CRC is not checked (libpng only warns about those).
  Bytes bad_text = good;
  bad_text[8 + 25 + 8 + 3] ^= 0x01;  // tEXt follows the signature and IHDR (8 + 25 bytes)
  EXPECT_FALSE(decode_png(bad_text, "ok.png").empty());

  // Image data that inflates to less than the image: a 37x23 header over a 37x22 stream.
  PngSpec shorter = s;
  shorter.height = 22;
  Bytes lying = make_png(shorter, random_pixels(shorter, 3, 9));
  lying[8 + 8 + 7] = 23;  // IHDR height, low byte
  const std::uint32_t crc = libdeflate_crc32(0, lying.data() + 12, 17);
  for (int i = 0; i < 4; ++i)
    lying[8 + 8 + 13 + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(crc >> (24 - 8 * i));
  EXPECT_THAT(error_of(lying), HasSubstr("inflates to"));

  Bytes no_idat{0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  Bytes ihdr(good.begin() + 16, good.begin() + 29);
  chunk(no_idat, "IHDR", ihdr);
  chunk(no_idat, "IEND", {});
  EXPECT_THAT(error_of(no_idat), HasSubstr("no image data"));
}

}  // namespace
}  // namespace qdslam
