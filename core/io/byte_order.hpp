// Internal: loading and storing fixed-size numbers in little- or big-endian byte order from raw
// buffers (PLY and PCD bodies), independent of the host's byte order.
#pragma once

#include <bit>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace qdslam::io_detail {

template <class U>
constexpr U byte_swap(U v) {
  static_assert(std::is_unsigned_v<U>);
  if constexpr (sizeof(U) == 1) {
    return v;
  } else if constexpr (sizeof(U) == 2) {
    return static_cast<U>(__builtin_bswap16(v));
  } else if constexpr (sizeof(U) == 4) {
    return static_cast<U>(__builtin_bswap32(v));
  } else {
    static_assert(sizeof(U) == 8);
    return static_cast<U>(__builtin_bswap64(v));
  }
}

template <std::size_t N>
struct UintOfSize;
template <>
struct UintOfSize<1> { using type = std::uint8_t; };
template <>
struct UintOfSize<2> { using type = std::uint16_t; };
template <>
struct UintOfSize<4> { using type = std::uint32_t; };
template <>
struct UintOfSize<8> { using type = std::uint64_t; };

// Reads a T stored at p in little-endian (big_endian=false) or big-endian order.
template <class T>
inline T load_value(const char* p, bool big_endian) {
  using U = typename UintOfSize<sizeof(T)>::type;
  U u;
  std::memcpy(&u, p, sizeof(U));
  const bool host_big = std::endian::native == std::endian::big;
  if (big_endian != host_big) u = byte_swap(u);
  return std::bit_cast<T>(u);
}

// Stores v at p in little-endian order.
template <class T>
inline void store_le(char* p, T v) {
  using U = typename UintOfSize<sizeof(T)>::type;
  U u = std::bit_cast<U>(v);
  if constexpr (std::endian::native == std::endian::big) u = byte_swap(u);
  std::memcpy(p, &u, sizeof(U));
}

}  // namespace qdslam::io_detail
