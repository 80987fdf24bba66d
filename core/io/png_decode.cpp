// PNG decoding for the common 8-bit images (see png_decode.hpp). The format: an 8-byte signature,
// then chunks (4-byte big-endian length, 4-byte type, data, CRC-32 of type and data); IHDR gives
// the size and pixel format, the IDAT chunks concatenated are one zlib stream of the rows, each
// row preceded by its filter type (PNG specification, ISO/IEC 15948, sections 5, 9 and 11).
#include "core/io/png_decode.hpp"

#include <libdeflate.h>

#include <array>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <vector>

#include "core/base/error.hpp"
#include "core/io/byte_order.hpp"

namespace qdslam {
namespace {

constexpr std::array<std::uint8_t, 8> kSignature{0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

// PNG's integers are big-endian.
std::uint32_t be32(const std::uint8_t* p) {
  return io_detail::load_value<std::uint32_t>(reinterpret_cast<const char*>(p), true);
}

bool is_type(const std::uint8_t* p, const char* type) { return std::memcmp(p, type, 4) == 0; }

struct DecompressorDeleter {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

// Per thread, kept across calls: a decompressor (allocating one costs more than a small image's
// inflation) and the buffers of the compressed and the inflated data — fresh multi-megabyte
// buffers would be faulted in page by page on every frame, which costs more than the inflation.
struct Scratch {
  std::unique_ptr<libdeflate_decompressor, DecompressorDeleter> decompressor{libdeflate_alloc_decompressor()};
  std::vector<std::uint8_t> stream, raw;
};
Scratch& scratch() {
  thread_local Scratch s;
  if (!s.decompressor) throw IoError("PNG decoding: libdeflate could not allocate a decompressor");
  return s;
}

// The Paeth predictor of the specification (9.4): the neighbour closest to left + up - upper left.
std::uint8_t paeth(int a, int b, int c) {
  const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
  if (pa <= pb && pa <= pc) return static_cast<std::uint8_t>(a);
  return static_cast<std::uint8_t>(pb <= pc ? b : c);
}

// Undoes row filter `filter` in place; `prior` is the unfiltered row above (zeros for the first),
// `bpp` the bytes per pixel. Sub (1) is undone by unfilter_sub_into() instead.
void unfilter(std::uint8_t filter, std::uint8_t* row, const std::uint8_t* prior, std::size_t n, std::size_t bpp) {
  switch (filter) {
    case 0:
      return;
    case 2:  // Up
      for (std::size_t i = 0; i < n; ++i) row[i] = static_cast<std::uint8_t>(row[i] + prior[i]);
      return;
    case 3:  // Average of left and up
      for (std::size_t i = 0; i < n; ++i) {
        const int left = i >= bpp ? row[i - bpp] : 0;
        row[i] = static_cast<std::uint8_t>(row[i] + ((left + prior[i]) >> 1));
      }
      return;
    case 4:  // Paeth
      for (std::size_t i = 0; i < n; ++i) {
        const int left = i >= bpp ? row[i - bpp] : 0, upper_left = i >= bpp ? prior[i - bpp] : 0;
        row[i] = static_cast<std::uint8_t>(row[i] + paeth(left, prior[i], upper_left));
      }
      return;
    default:
      break;
  }
}

// The Sub filter undone and the row copied out (red and blue swapped) in one pass, with the running
// sums of each channel in registers: the in-place loop of unfilter() waits on the store of the byte
// a pixel to the left before it can add it, which made Sub rows (every row of the generator's, the
// clinical preset's and KITTI's frames) the slowest part of decoding after the inflation.
template <std::size_t C>
void unfilter_sub_into(std::uint8_t* row, std::uint8_t* dst, std::size_t n) {
  std::uint8_t sum[C];
  for (std::size_t k = 0; k < C; ++k) sum[k] = 0;
  for (std::size_t i = 0; i < n; i += C) {
    for (std::size_t k = 0; k < C; ++k) {
      sum[k] = static_cast<std::uint8_t>(sum[k] + row[i + k]);
      row[i + k] = sum[k];
    }
    if constexpr (C == 1) {
      dst[i] = sum[0];
    } else {
      dst[i] = sum[2];
      dst[i + 1] = sum[1];
      dst[i + 2] = sum[0];
      if constexpr (C == 4) dst[i + 3] = sum[3];
    }
  }
}

}  // namespace

cv::Mat decode_png(std::span<const std::uint8_t> file, const std::string& name) {
  if (file.size() < kSignature.size() || std::memcmp(file.data(), kSignature.data(), kSignature.size()) != 0) return {};
  auto damaged = [&name](const std::string& why) { return IoError(name + ": damaged PNG: " + why); };
  std::uint32_t width = 0, height = 0;
  int channels = 0;
  bool header = false;
  Scratch& work = scratch();
  std::vector<std::uint8_t>& stream = work.stream;  // the IDAT chunks' data, in order
  stream.clear();
  std::size_t pos = kSignature.size();
  bool ended = false;
  while (!ended) {
    if (file.size() - pos < 12) throw damaged("it ends inside a chunk header (no IEND)");
    const std::uint8_t* chunk = file.data() + pos;
    const std::uint32_t length = be32(chunk);
    if (length > file.size() - pos - 12) throw damaged("a chunk's length runs past the end of the file");
    const std::uint8_t* type = chunk + 4;
    const std::uint8_t* data = chunk + 8;
    const std::uint32_t crc = be32(data + length);
    // As libpng: a critical chunk (upper-case first letter) must match its CRC; an ancillary one
    // (metadata) is not read here.
    const bool critical = (type[0] & 0x20) == 0;
    if (critical && libdeflate_crc32(0, type, length + 4) != crc)
      throw damaged("the CRC of chunk '" + std::string(reinterpret_cast<const char*>(type), 4) + "' does not match");
    if (is_type(type, "IHDR")) {
      if (length != 13) throw damaged("IHDR is " + std::to_string(length) + " bytes, not 13");
      width = be32(data);
      height = be32(data + 4);
      const int depth = data[8], colour = data[9], interlace = data[12];
      if (width == 0 || height == 0 || width > (1u << 16) || height > (1u << 16))
        throw damaged("image size " + std::to_string(width) + "x" + std::to_string(height));
      if (depth != 8 || interlace != 0) return {};
      channels = colour == 0 ? 1 : colour == 2 ? 3 : colour == 6 ? 4 : 0;
      if (channels == 0) return {};  // palette, grey with alpha
      header = true;
    } else if (is_type(type, "tRNS") || is_type(type, "PLTE")) {
      return {};  // transparency or a palette: OpenCV's conversions apply
    } else if (is_type(type, "IDAT")) {
      if (!header) throw damaged("image data before IHDR");
      stream.insert(stream.end(), data, data + length);
    } else if (is_type(type, "IEND")) {
      ended = true;
    }
    pos += 12 + static_cast<std::size_t>(length);
  }
  if (!header) throw damaged("no IHDR chunk");
  if (stream.empty()) throw damaged("no image data (IDAT)");
  const std::size_t row_bytes = static_cast<std::size_t>(width) * static_cast<std::size_t>(channels);
  const std::size_t expected = (row_bytes + 1) * height;
  std::vector<std::uint8_t>& raw = work.raw;
  raw.resize(expected);
  std::size_t got = 0;
  const libdeflate_result r =
      libdeflate_zlib_decompress(work.decompressor.get(), stream.data(), stream.size(), raw.data(), raw.size(), &got);
  if (r == LIBDEFLATE_INSUFFICIENT_SPACE) throw damaged("the image data inflates to more than the image");
  if (r != LIBDEFLATE_SUCCESS) throw damaged("the image data does not inflate (corrupt zlib stream)");
  if (got != expected)
    throw damaged("the image data inflates to " + std::to_string(got) + " bytes, not the " + std::to_string(expected) +
                  " of a " + std::to_string(width) + "x" + std::to_string(height) + " image");
  cv::Mat out(static_cast<int>(height), static_cast<int>(width), CV_8UC(channels));
  const std::vector<std::uint8_t> zeros(row_bytes, 0);
  const std::uint8_t* prior = zeros.data();
  const auto c = static_cast<std::size_t>(channels);
  for (std::uint32_t y = 0; y < height; ++y) {
    std::uint8_t* filtered = raw.data() + static_cast<std::size_t>(y) * (row_bytes + 1);
    const std::uint8_t filter = filtered[0];
    if (filter > 4)
      throw damaged("row " + std::to_string(y) + " has the unknown filter type " + std::to_string(filter));
    // Unfiltered in place (the next row's filter reads this one as the file has it), then copied
    // into the Mat while it is in the cache, red and blue swapped as OpenCV orders colour.
    std::uint8_t* row = filtered + 1;
    std::uint8_t* dst = out.ptr<std::uint8_t>(static_cast<int>(y));
    const std::uint8_t* above = prior;
    prior = row;
    if (filter == 1) {
      if (c == 1)
        unfilter_sub_into<1>(row, dst, row_bytes);
      else if (c == 3)
        unfilter_sub_into<3>(row, dst, row_bytes);
      else
        unfilter_sub_into<4>(row, dst, row_bytes);
      continue;
    }
    unfilter(filter, row, above, row_bytes, c);
    if (c == 1) {
      std::memcpy(dst, row, row_bytes);
    } else {
      for (std::size_t x = 0; x < row_bytes; x += c) {
        dst[x] = row[x + 2];
        dst[x + 1] = row[x + 1];
        dst[x + 2] = row[x];
        if (c == 4) dst[x + 3] = row[x + 3];
      }
    }
  }
  return out;
}

}  // namespace qdslam
