// The ncc matcher's window kernels, written once for any vector width: `S` supplies the lanes
// (ncc_matcher.cpp: SSE2, ncc_kernels_avx2.cpp: AVX2, compiled with -mavx2 and called only on a
// CPU that has it). Internal to the plugin.
#pragma once

#include <cstddef>
#include <cstdint>

namespace qdslam::ncc_kernels {

// Zero int16 elements after the last pixel: the vector kernels read a window row in whole blocks
// (8 lanes with SSE2, 16 with AVX2), up to 15 elements past the window's last pixel.
inline constexpr std::size_t kPixelPadding = 16;
// The widest window the vector kernels take (two 16-lane blocks per row); wider ones are summed
// by the portable loops. A lane's int16 sum of one window column (<= 32 * 255) fits.
inline constexpr int kMaxVectorWindow = 32;
static_assert(kMaxVectorWindow * 255 <= INT16_MAX, "a lane's int16 sum of one window column must not overflow");

// The sums of a window pair over the pixels valid in both: count, sum of a, sum of b, sums of
// squares and the cross sum.
struct JointSums {
  std::int64_t cnt = 0, s1 = 0, s2 = 0, q1 = 0, q2 = 0, x12 = 0;
};

// The dot product of two n x n int16 windows, kBlocks blocks per row, the second window's lanes
// past the row zeroed in the last block. Reads up to kLanes - 1 elements past a row's last pixel:
// the buffers are padded (kPixelPadding).
template <class S, int kBlocks>
[[gnu::always_inline]] inline std::int32_t window_dot(const std::int16_t* pa, const std::int16_t* pb, int stride_a,
                                                      int stride_b, int n) {
  const typename S::V tail = S::head(n - S::kLanes * (kBlocks - 1));
  typename S::V acc = S::zero();
  for (int y = 0; y < n; ++y, pa += stride_a, pb += stride_b) {
    for (int blk = 0; blk + 1 < kBlocks; ++blk)
      acc = S::add32(acc, S::madd(S::load(pa + S::kLanes * blk), S::load(pb + S::kLanes * blk)));
    const int last = S::kLanes * (kBlocks - 1);
    acc = S::add32(acc, S::madd(S::load(pa + last), S::and_(S::load(pb + last), tail)));
  }
  return S::total(acc);
}

// joint sums with kBlocks blocks per row (see window_dot). Per block: the joint keep mask, the
// two windows' joint pixels, the count and plain sums in int16 lanes (<= kMaxVectorWindow rows of
// <= 255), the squares and the cross products in int32 multiply-adds.
template <class S, int kBlocks>
[[gnu::always_inline]] inline JointSums joint_sums(const std::int16_t* pa, const std::int16_t* ka,
                                                   const std::int16_t* pb, const std::int16_t* kb, int stride_a,
                                                   int stride_ka, int stride_b, int stride_kb, int n) {
  using V = typename S::V;
  const V tail = S::head(n - S::kLanes * (kBlocks - 1));
  V cnt = S::zero(), s1 = cnt, s2 = cnt, q1 = cnt, q2 = cnt, x12 = cnt;
  for (int y = 0; y < n; ++y, pa += stride_a, ka += stride_ka, pb += stride_b, kb += stride_kb) {
    for (int blk = 0; blk < kBlocks; ++blk) {
      const int o = S::kLanes * blk;
      V m = S::and_(S::load(ka + o), S::load(kb + o));
      if (blk == kBlocks - 1) m = S::and_(m, tail);
      const V va = S::and_(S::load(pa + o), m), vb = S::and_(S::load(pb + o), m);
      cnt = S::sub16(cnt, m);  // m is -1 where both are valid
      s1 = S::add16(s1, va);
      s2 = S::add16(s2, vb);
      q1 = S::add32(q1, S::madd(va, va));
      q2 = S::add32(q2, S::madd(vb, vb));
      x12 = S::add32(x12, S::madd(va, vb));
    }
  }
  const V one = S::ones16();
  JointSums j;
  j.cnt = S::total(S::madd(cnt, one));
  j.s1 = S::total(S::madd(s1, one));
  j.s2 = S::total(S::madd(s2, one));
  j.q1 = S::total(q1);
  j.q2 = S::total(q2);
  j.x12 = S::total(x12);
  return j;
}

#if defined(__x86_64__) && defined(__GNUC__)
// ncc_kernels_avx2.cpp: windows up to kMaxVectorWindow wide (the matcher gives wider ones to its
// portable loops).
std::int32_t window_dot_avx2(const std::int16_t* pa, const std::int16_t* pb, int stride_a, int stride_b, int n);
JointSums joint_sums_avx2(const std::int16_t* pa, const std::int16_t* ka, const std::int16_t* pb,
                          const std::int16_t* kb, int stride_a, int stride_ka, int stride_b, int stride_kb, int n);
#endif

}  // namespace qdslam::ncc_kernels
