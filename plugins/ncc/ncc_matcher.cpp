// ZNCC matcher (see ncc_matcher.hpp). Per image, running box sums of I, I^2 and of the invalid
// mask give every window's sum, norm and invalid count; a score of two fully valid windows is then
// one integer dot product of two int16 windows plus a few multiplications. Windows that hold a few
// invalid pixels (specular sparkles, the rim of the field of view) are scored over the pixels
// valid in both windows, with the sums computed for that pair (partial_score): highlights are
// small and sparse, so few windows take that path.
#include "plugins/ncc/ncc_matcher.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "core/base/error.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#define QDSLAM_NCC_SSE2 1
#endif

namespace qdslam {
namespace {

// Zero int16 elements after the last pixel: the SSE2 dot product reads a window row in whole
// 8-element blocks, up to 7 elements past the window's last pixel.
constexpr std::size_t kPixelPadding = 8;

// One image prepared for scoring windows centred at its pixels.
struct PreparedImage {
  int width = 0, height = 0;
  std::vector<std::int16_t> pixels;  // row-major copy (+ kPixelPadding), int16 so that the dot product vectorises
  std::vector<std::int32_t> sum;     // window sum per centre pixel
  std::vector<float> inv_norm;       // 1 / sqrt(n * sum(I^2) - sum(I)^2); 0 = no fully valid window here
  // Per centre pixel: 0 = every pixel of the window valid (the fast path), kUnscorable = centre
  // invalid or more invalid pixels than allowed, else partial (some invalid pixels).
  std::vector<std::uint8_t> state;
  // With a mask: per pixel 1 = usable (int16, + kPixelPadding) and the pixels times it, so that a
  // partial window's sums are dot products too. Empty without a mask (every pixel usable).
  std::vector<std::int16_t> valid, masked;
};

constexpr std::uint8_t kFullWindow = 0, kPartialWindow = 1, kUnscorable = 2;

void check_image(const cv::Mat& image, const cv::Mat& valid, const char* which) {
  if (image.empty() || image.type() != CV_8UC1)
    throw InputError(std::string("ncc matcher: the ") + which + " image must be a non-empty 8-bit single-channel image");
  if (!valid.empty() && (valid.type() != CV_8UC1 || valid.size() != image.size()))
    throw InputError(std::string("ncc matcher: the ") + which +
                     " valid mask must be empty or 8-bit single-channel of the image's size");
}

PreparedImage prepare_image(const cv::Mat& image, const cv::Mat& valid, const NccOptions& o) {
  PreparedImage p;
  p.width = image.cols;
  p.height = image.rows;
  const std::size_t w = static_cast<std::size_t>(p.width), h = static_cast<std::size_t>(p.height);
  p.pixels.assign(w * h + kPixelPadding, 0);
  p.sum.assign(w * h, 0);
  p.inv_norm.assign(w * h, 0.0f);
  p.state.assign(w * h, kUnscorable);
  // A mask without a masked pixel (a frame fully in view, no highlight) makes no window partial:
  // its copies would only cost a pass and 4 bytes per pixel.
  if (!valid.empty() && cv::countNonZero(valid) < valid.rows * valid.cols) {
    p.valid.assign(w * h + kPixelPadding, 0);
    p.masked.assign(w * h + kPixelPadding, 0);
    for (std::size_t y = 0; y < h; ++y) {
      const std::uint8_t* m = valid.ptr<std::uint8_t>(static_cast<int>(y));
      const std::uint8_t* row = image.ptr<std::uint8_t>(static_cast<int>(y));
      for (std::size_t x = 0; x < w; ++x) {
        p.valid[y * w + x] = m[x] != 0 ? 1 : 0;
        p.masked[y * w + x] = m[x] != 0 ? row[x] : 0;
      }
    }
  }
  for (std::size_t y = 0; y < h; ++y) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(static_cast<int>(y));
    for (std::size_t x = 0; x < w; ++x) p.pixels[y * w + x] = row[x];
  }
  const int r = o.window / 2;
  const std::int64_t n = static_cast<std::int64_t>(o.window) * o.window;
  const auto max_bad = static_cast<std::int32_t>(std::floor(o.max_invalid_fraction * static_cast<double>(n)));
  // Compare n*SS - S^2 = n^2 * variance against the threshold without a square root.
  const double min_var_n2 = o.min_std * o.min_std * static_cast<double>(n * n);
  if (p.width < o.window || p.height < o.window) return p;
  // Window sums by running column sums (a window's sum of squares, <= 361 * 255^2 for N = 19,
  // fits in 32 bits; whole-image integrals would not and would cost far more memory).
  std::vector<std::int32_t> c1(w, 0), c2(w, 0), cb(w, 0);
  auto add_row = [&](int y, int sign) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(y);
    const std::uint8_t* m = valid.empty() ? nullptr : valid.ptr<std::uint8_t>(y);
    for (std::size_t x = 0; x < w; ++x) {
      const std::int32_t v = row[x];
      c1[x] += sign * v;
      c2[x] += sign * v * v;
      cb[x] += sign * ((m && m[x] == 0) ? 1 : 0);
    }
  };
  for (int y = 0; y < o.window - 1; ++y) add_row(y, 1);
  for (int y = r; y + r < p.height; ++y) {
    add_row(y + r, 1);
    std::int32_t s1 = 0, s2 = 0, sb = 0;
    for (int x = 0; x < o.window - 1; ++x) {
      s1 += c1[static_cast<std::size_t>(x)];
      s2 += c2[static_cast<std::size_t>(x)];
      sb += cb[static_cast<std::size_t>(x)];
    }
    const std::uint8_t* mrow = valid.empty() ? nullptr : valid.ptr<std::uint8_t>(y);
    for (int x = r; x + r < p.width; ++x) {
      const std::size_t in = static_cast<std::size_t>(x + r);
      s1 += c1[in];
      s2 += c2[in];
      sb += cb[in];
      const std::size_t idx = static_cast<std::size_t>(y) * w + static_cast<std::size_t>(x);
      const std::int64_t var_n2 = n * s2 - static_cast<std::int64_t>(s1) * s1;
      if ((!mrow || mrow[x] != 0) && sb <= max_bad) {
        if (sb > 0) {
          p.state[idx] = kPartialWindow;  // its statistics depend on the other window's mask
        } else if (var_n2 > 0 && static_cast<double>(var_n2) >= min_var_n2) {
          p.state[idx] = kFullWindow;
          p.sum[idx] = s1;
          p.inv_norm[idx] = static_cast<float>(1.0 / std::sqrt(static_cast<double>(var_n2)));
        }
      }
      const std::size_t out = static_cast<std::size_t>(x - r);
      s1 -= c1[out];
      s2 -= c2[out];
      sb -= cb[out];
    }
    add_row(y - r, -1);
  }
  return p;
}

#ifdef QDSLAM_NCC_SSE2
// Lanes 0 .. k-1 of an 8-lane int16 vector set (k in 1..8): the last block of a window row, whose
// other lanes belong to the next columns (or to the padding after the last row).
__m128i tail_mask(int k) {
  alignas(16) std::int16_t m[8];
  for (int i = 0; i < 8; ++i) m[i] = static_cast<std::int16_t>(i < k ? -1 : 0);
  return _mm_load_si128(reinterpret_cast<const __m128i*>(m));
}

// A window row as kBlocks 8-lane multiply-adds, the last with the second window's lanes past the
// row zeroed. Integer sums, so the result is exactly the scalar loop's.
template <int kBlocks>
std::int32_t window_dot_sse2(const std::int16_t* pa, const std::int16_t* pb, int stride_a, int stride_b, int n) {
  const __m128i tail = tail_mask(n - 8 * (kBlocks - 1));
  __m128i acc = _mm_setzero_si128();
  for (int y = 0; y < n; ++y, pa += stride_a, pb += stride_b) {
    const auto* a = reinterpret_cast<const __m128i*>(pa);
    const auto* b = reinterpret_cast<const __m128i*>(pb);
    for (int blk = 0; blk + 1 < kBlocks; ++blk)
      acc = _mm_add_epi32(acc, _mm_madd_epi16(_mm_loadu_si128(a + blk), _mm_loadu_si128(b + blk)));
    acc = _mm_add_epi32(
        acc, _mm_madd_epi16(_mm_loadu_si128(a + kBlocks - 1), _mm_and_si128(_mm_loadu_si128(b + kBlocks - 1), tail)));
  }
  acc = _mm_add_epi32(acc, _mm_shuffle_epi32(acc, _MM_SHUFFLE(1, 0, 3, 2)));
  acc = _mm_add_epi32(acc, _mm_shuffle_epi32(acc, _MM_SHUFFLE(2, 3, 0, 1)));
  return _mm_cvtsi128_si32(acc);
}
#endif

// The dot product of two n x n int16 windows. With SSE2 (every x86-64 CPU) windows up to 24 wide
// (the paper's N = 19: three blocks per row, the last with 3 lanes) are 8-lane multiply-adds,
// which read up to 7 elements past a row's last pixel: the buffers are padded (kPixelPadding).
std::int32_t window_dot(const std::int16_t* pa, const std::int16_t* pb, int stride_a, int stride_b, int n) {
#ifdef QDSLAM_NCC_SSE2
  switch ((n + 7) / 8) {
    case 1:
      return window_dot_sse2<1>(pa, pb, stride_a, stride_b, n);
    case 2:
      return window_dot_sse2<2>(pa, pb, stride_a, stride_b, n);
    case 3:
      return window_dot_sse2<3>(pa, pb, stride_a, stride_b, n);
    default:
      break;
  }
#endif
  std::int32_t dot = 0;
  for (int y = 0; y < n; ++y, pa += stride_a, pb += stride_b) {
    std::int32_t row = 0;
    for (int x = 0; x < n; ++x) row += static_cast<std::int32_t>(pa[x]) * static_cast<std::int32_t>(pb[x]);
    dot += row;
  }
  return dot;
}

// The sums of a partial window pair over the pixels valid in both: count, sum of a, sum of b,
// sums of squares and the cross sum. `ka`, `kb`: 0/1 masks; `ma`, `mb`: pixels times their mask
// (a mask may be one row of ones read with stride 0 when that image has none). Strides per buffer.
struct JointSums {
  std::int64_t cnt = 0, s1 = 0, s2 = 0, q1 = 0, q2 = 0, x12 = 0;
};

#ifdef QDSLAM_NCC_SSE2
// joint_sums() for windows of kBlocks 8-lane blocks per row (see window_dot_sse2).
template <int kBlocks>
JointSums joint_sums_sse2(const std::int16_t* ma, const std::int16_t* ka, const std::int16_t* mb,
                          const std::int16_t* kb, int stride_ma, int stride_ka, int stride_mb, int stride_kb, int n) {
  // Each product is at most 255 * 255, a lane pair's sum fits int32 many times over 24 rows.
  const __m128i tail = tail_mask(n - 8 * (kBlocks - 1));
  __m128i cnt = _mm_setzero_si128(), s1 = cnt, s2 = cnt, q1 = cnt, q2 = cnt, x12 = cnt;
  for (int y = 0; y < n; ++y, ma += stride_ma, ka += stride_ka, mb += stride_mb, kb += stride_kb) {
    for (int blk = 0; blk < kBlocks; ++blk) {
      const __m128i va = _mm_loadu_si128(reinterpret_cast<const __m128i*>(ma) + blk);
      const __m128i wa = _mm_loadu_si128(reinterpret_cast<const __m128i*>(ka) + blk);
      __m128i vb = _mm_loadu_si128(reinterpret_cast<const __m128i*>(mb) + blk);
      __m128i wb = _mm_loadu_si128(reinterpret_cast<const __m128i*>(kb) + blk);
      if (blk == kBlocks - 1) {  // the row's last columns: the other lanes belong to the next ones
        vb = _mm_and_si128(vb, tail);
        wb = _mm_and_si128(wb, tail);
      }
      cnt = _mm_add_epi32(cnt, _mm_madd_epi16(wa, wb));
      s1 = _mm_add_epi32(s1, _mm_madd_epi16(va, wb));
      s2 = _mm_add_epi32(s2, _mm_madd_epi16(wa, vb));
      x12 = _mm_add_epi32(x12, _mm_madd_epi16(va, vb));
      q1 = _mm_add_epi32(q1, _mm_madd_epi16(va, _mm_mullo_epi16(va, wb)));
      q2 = _mm_add_epi32(q2, _mm_madd_epi16(vb, _mm_mullo_epi16(vb, wa)));
    }
  }
  auto total = [](__m128i v) {
    v = _mm_add_epi32(v, _mm_shuffle_epi32(v, _MM_SHUFFLE(1, 0, 3, 2)));
    v = _mm_add_epi32(v, _mm_shuffle_epi32(v, _MM_SHUFFLE(2, 3, 0, 1)));
    return static_cast<std::int64_t>(_mm_cvtsi128_si32(v));
  };
  JointSums j;
  j.cnt = total(cnt);
  j.s1 = total(s1);
  j.s2 = total(s2);
  j.q1 = total(q1);
  j.q2 = total(q2);
  j.x12 = total(x12);
  return j;
}
#endif

JointSums joint_sums(const std::int16_t* ma, const std::int16_t* ka, const std::int16_t* mb, const std::int16_t* kb,
                     int stride_ma, int stride_ka, int stride_mb, int stride_kb, int n) {
#ifdef QDSLAM_NCC_SSE2
  switch ((n + 7) / 8) {
    case 1:
      return joint_sums_sse2<1>(ma, ka, mb, kb, stride_ma, stride_ka, stride_mb, stride_kb, n);
    case 2:
      return joint_sums_sse2<2>(ma, ka, mb, kb, stride_ma, stride_ka, stride_mb, stride_kb, n);
    case 3:
      return joint_sums_sse2<3>(ma, ka, mb, kb, stride_ma, stride_ka, stride_mb, stride_kb, n);
    default:
      break;
  }
#endif
  JointSums j;
  for (int y = 0; y < n; ++y, ma += stride_ma, ka += stride_ka, mb += stride_mb, kb += stride_kb)
    for (int x = 0; x < n; ++x) {
      const std::int64_t m = static_cast<std::int64_t>(ka[x]) * kb[x];
      const std::int64_t va = m * ma[x], vb = m * mb[x];
      j.cnt += m;
      j.s1 += va;
      j.s2 += vb;
      j.q1 += va * va;
      j.q2 += vb * vb;
      j.x12 += va * vb;
    }
  return j;
}

class NccPairMatcher final : public PairMatcher {
 public:
  NccPairMatcher(PreparedImage first, PreparedImage second, const NccOptions& o)
      : a_(std::move(first)), b_(std::move(second)), n_(o.window), r_(o.window / 2),
        min_joint_(static_cast<int>(std::ceil((1.0 - o.max_invalid_fraction) * o.window * o.window))),
        min_var_n2_(o.min_std * o.min_std), ones_(static_cast<std::size_t>(std::max(24, o.window)), 1) {}

  float score(cv::Point a, cv::Point b) const override {
    if (!scorable(a_, a) || !scorable(b_, b)) return -1.0f;
    const std::size_t ia = index(a_, a), ib = index(b_, b);
    const std::uint8_t sa = a_.state[ia], sb = b_.state[ib];
    if (sa == kUnscorable || sb == kUnscorable) return -1.0f;
    if (sa == kPartialWindow || sb == kPartialWindow) return partial_score(a, b);
    const float ka = a_.inv_norm[ia], kb = b_.inv_norm[ib];
    if (ka == 0.0f || kb == 0.0f) return -1.0f;
    const std::int16_t* pa = &a_.pixels[index(a_, {a.x - r_, a.y - r_})];
    const std::int16_t* pb = &b_.pixels[index(b_, {b.x - r_, b.y - r_})];
    const std::int32_t dot = window_dot(pa, pb, a_.width, b_.width, n_);
    const std::int64_t num = static_cast<std::int64_t>(n_) * n_ * dot -
                             static_cast<std::int64_t>(a_.sum[ia]) * static_cast<std::int64_t>(b_.sum[ib]);
    const double s = static_cast<double>(num) * static_cast<double>(ka) * static_cast<double>(kb);
    return static_cast<float>(std::clamp(s, -1.0, 1.0));
  }

  Best best_of(cv::Point a, std::span<const cv::Point> candidates) const override {
    Best best;
    scratch_.resize(candidates.size());
    if (!scorable(a_, a)) return best;
    const std::size_t ia = index(a_, a);
    if (a_.state[ia] == kUnscorable || (a_.state[ia] == kFullWindow && a_.inv_norm[ia] == 0.0f)) return best;
    for (std::size_t i = 0; i < candidates.size(); ++i) {
      scratch_[i] = score(a, candidates[i]);
      if (scratch_[i] > best.score) {
        best.score = scratch_[i];
        best.index = static_cast<int>(i);
      }
    }
    if (best.index < 0) return best;
    // Same rule as the default: the runner-up must lie outside the winner's own +-2 px peak.
    const cv::Point w = candidates[static_cast<std::size_t>(best.index)];
    for (std::size_t i = 0; i < candidates.size(); ++i) {
      const cv::Point d = candidates[i] - w;
      if (std::abs(d.x) <= 2 && std::abs(d.y) <= 2) continue;
      best.second_score = std::max(best.second_score, scratch_[i]);
    }
    return best;
  }

 private:
  // ZNCC over the pixels valid in both windows, each window's mean and norm taken over those
  // pixels only; -1 when fewer than min_joint_ remain or either part is flat (below min_std).
  float partial_score(cv::Point a, cv::Point b) const {
    const std::size_t ia = index(a_, {a.x - r_, a.y - r_}), ib = index(b_, {b.x - r_, b.y - r_});
    // An image without a mask reads its plain pixels and a window of ones.
    const std::int16_t* ma = a_.valid.empty() ? &a_.pixels[ia] : &a_.masked[ia];
    const std::int16_t* mb = b_.valid.empty() ? &b_.pixels[ib] : &b_.masked[ib];
    const std::int16_t* ka = a_.valid.empty() ? ones_.data() : &a_.valid[ia];
    const std::int16_t* kb = b_.valid.empty() ? ones_.data() : &b_.valid[ib];
    const int ska = a_.valid.empty() ? 0 : a_.width, skb = b_.valid.empty() ? 0 : b_.width;
    const JointSums j = joint_sums(ma, ka, mb, kb, a_.width, ska, b_.width, skb, n_);
    if (j.cnt < min_joint_) return -1.0f;
    const std::int64_t va = j.cnt * j.q1 - j.s1 * j.s1, vb = j.cnt * j.q2 - j.s2 * j.s2;
    if (va <= 0 || vb <= 0) return -1.0f;
    const double c2 = static_cast<double>(j.cnt) * static_cast<double>(j.cnt);
    if (static_cast<double>(va) < min_var_n2_ * c2 || static_cast<double>(vb) < min_var_n2_ * c2) return -1.0f;
    const double s = static_cast<double>(j.cnt * j.x12 - j.s1 * j.s2) /
                     std::sqrt(static_cast<double>(va) * static_cast<double>(vb));
    return static_cast<float>(std::clamp(s, -1.0, 1.0));
  }

  bool scorable(const PreparedImage& p, cv::Point c) const {
    return c.x >= r_ && c.y >= r_ && c.x + r_ < p.width && c.y + r_ < p.height;
  }
  static std::size_t index(const PreparedImage& p, cv::Point c) {
    return static_cast<std::size_t>(c.y) * static_cast<std::size_t>(p.width) + static_cast<std::size_t>(c.x);
  }

  PreparedImage a_, b_;
  int n_, r_;
  int min_joint_;      // pixels valid in both windows a partial score needs
  double min_var_n2_;  // min_std^2: a partial window's variance must reach it
  std::vector<std::int16_t> ones_;  // the mask row of an image without a mask (read with stride 0)
  mutable std::vector<float> scratch_;  // best_of's scores; a PairMatcher serves one thread at a time
};

}  // namespace

NccMatcher::NccMatcher(const NccOptions& options) : options_(options) {
  if (options.window < 3 || options.window % 2 == 0)
    throw ConfigError("ncc matcher: window " + std::to_string(options.window) + " must be odd and >= 3");
  if (!(options.max_invalid_fraction >= 0.0 && options.max_invalid_fraction <= 1.0))
    throw ConfigError("ncc matcher: parameter 'max_invalid_fraction' = " + std::to_string(options.max_invalid_fraction) +
                      " must lie in [0, 1]");
  if (!(options.min_std >= 0.0 && options.min_std <= 255.0))
    throw ConfigError("ncc matcher: parameter 'min_std' = " + std::to_string(options.min_std) +
                      " must lie in [0, 255]");
}

std::unique_ptr<PairMatcher> NccMatcher::prepare(const cv::Mat& first, const cv::Mat& first_valid,
                                                 const cv::Mat& second, const cv::Mat& second_valid) const {
  check_image(first, first_valid, "first");
  check_image(second, second_valid, "second");
  return std::make_unique<NccPairMatcher>(prepare_image(first, first_valid, options_),
                                          prepare_image(second, second_valid, options_), options_);
}

float ncc_reference(const cv::Mat& first, const cv::Mat& second, cv::Point a, cv::Point b, int window) {
  const int r = window / 2;
  const cv::Rect ra(a.x - r, a.y - r, window, window), rb(b.x - r, b.y - r, window, window);
  if ((ra & cv::Rect(0, 0, first.cols, first.rows)) != ra || (rb & cv::Rect(0, 0, second.cols, second.rows)) != rb)
    return -1.0f;
  double ma = 0, mb = 0;
  for (int y = 0; y < window; ++y)
    for (int x = 0; x < window; ++x) {
      ma += first.at<std::uint8_t>(ra.y + y, ra.x + x);
      mb += second.at<std::uint8_t>(rb.y + y, rb.x + x);
    }
  const double n = static_cast<double>(window) * window;
  ma /= n;
  mb /= n;
  double sab = 0, saa = 0, sbb = 0;
  for (int y = 0; y < window; ++y)
    for (int x = 0; x < window; ++x) {
      const double da = first.at<std::uint8_t>(ra.y + y, ra.x + x) - ma;
      const double db = second.at<std::uint8_t>(rb.y + y, rb.x + x) - mb;
      sab += da * db;
      saa += da * da;
      sbb += db * db;
    }
  if (saa <= 0 || sbb <= 0) return -1.0f;
  return static_cast<float>(sab / std::sqrt(saa * sbb));
}

}  // namespace qdslam
