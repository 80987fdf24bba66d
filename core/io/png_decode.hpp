// A fast path for the PNG frames replays read: 8-bit, non-interlaced grey, RGB or RGBA images,
// inflated with libdeflate (whole-buffer, about twice zlib's speed, which is most of what
// cv::imread spends on such a file) and unfiltered here. The result is cv::imread's with
// cv::IMREAD_UNCHANGED: CV_8UC1, BGR CV_8UC3 or BGRA CV_8UC4.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <span>
#include <string>

namespace qdslam {

// `file`: a whole PNG file; `name`: for error messages. Returns an empty Mat for a PNG this path
// does not handle (another bit depth, a palette, grey with alpha, interlacing, a tRNS chunk) or
// for data that is not a PNG: the caller decodes those with OpenCV. Throws IoError, naming the
// file and the fault, for a damaged PNG (a chunk running past the end, a CRC that does not match,
// a missing IHDR or IDAT, image data that does not inflate to the image's size, an unknown
// filter).
cv::Mat decode_png(std::span<const std::uint8_t> file, const std::string& name);

}  // namespace qdslam
