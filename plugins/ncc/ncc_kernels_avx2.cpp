// The ncc matcher's kernels with AVX2's 16 int16 lanes (two blocks per row of the paper's 19 px
// window, against three with SSE2). This file alone is compiled with -mavx2; the matcher calls it
// only after __builtin_cpu_supports("avx2").
#include <immintrin.h>

#include "plugins/ncc/ncc_kernels.hpp"

namespace qdslam::ncc_kernels {
namespace {

struct Avx2 {
  using V = __m256i;
  static constexpr int kLanes = 16;
  static V load(const std::int16_t* p) { return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)); }
  static V zero() { return _mm256_setzero_si256(); }
  static V ones16() { return _mm256_set1_epi16(1); }
  static V and_(V a, V b) { return _mm256_and_si256(a, b); }
  static V add16(V a, V b) { return _mm256_add_epi16(a, b); }
  static V sub16(V a, V b) { return _mm256_sub_epi16(a, b); }
  static V add32(V a, V b) { return _mm256_add_epi32(a, b); }
  static V madd(V a, V b) { return _mm256_madd_epi16(a, b); }
  static std::int32_t total(V v) {
    __m128i s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    s = _mm_add_epi32(s, _mm_shuffle_epi32(s, _MM_SHUFFLE(1, 0, 3, 2)));
    s = _mm_add_epi32(s, _mm_shuffle_epi32(s, _MM_SHUFFLE(2, 3, 0, 1)));
    return _mm_cvtsi128_si32(s);
  }
  // Lanes 0 .. k-1 all bits set (k in 1..kLanes): the last block of a window row.
  static V head(int k) {
    alignas(32) std::int16_t m[kLanes];
    for (int i = 0; i < kLanes; ++i) m[i] = static_cast<std::int16_t>(i < k ? -1 : 0);
    return _mm256_load_si256(reinterpret_cast<const __m256i*>(m));
  }
};

}  // namespace

std::int32_t window_dot_avx2(const std::int16_t* pa, const std::int16_t* pb, int stride_a, int stride_b, int n) {
  return n <= Avx2::kLanes ? window_dot<Avx2, 1>(pa, pb, stride_a, stride_b, n)
                           : window_dot<Avx2, 2>(pa, pb, stride_a, stride_b, n);
}

JointSums joint_sums_avx2(const std::int16_t* pa, const std::int16_t* ka, const std::int16_t* pb,
                          const std::int16_t* kb, int stride_a, int stride_ka, int stride_b, int stride_kb, int n) {
  return n <= Avx2::kLanes ? joint_sums<Avx2, 1>(pa, ka, pb, kb, stride_a, stride_ka, stride_b, stride_kb, n)
                           : joint_sums<Avx2, 2>(pa, ka, pb, kb, stride_a, stride_ka, stride_b, stride_kb, n);
}

}  // namespace qdslam::ncc_kernels
