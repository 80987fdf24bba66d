// Inline Hamming distance of two 32-byte descriptors for the vocabulary's inner loops (training
// runs it ~10^9 times; matching.hpp's out-of-line orb_distance is the same function).
#pragma once

#include <bit>
#include <cstdint>
#include <cstring>

namespace qdslam::place_detail {

inline int hamming32(const std::uint8_t* a, const std::uint8_t* b) {
  std::uint64_t x[4], y[4];
  std::memcpy(x, a, 32);
  std::memcpy(y, b, 32);
  return std::popcount(x[0] ^ y[0]) + std::popcount(x[1] ^ y[1]) + std::popcount(x[2] ^ y[2]) +
         std::popcount(x[3] ^ y[3]);
}

}  // namespace qdslam::place_detail
