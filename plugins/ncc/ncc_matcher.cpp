// ZNCC matcher (see ncc_matcher.hpp). Per image, running box sums of I, I^2 and of the invalid
// mask give every window's sum, norm and invalid count; a score of two fully valid windows is then
// one integer dot product of two int16 windows plus a few multiplications. Windows that hold a few
// invalid pixels (specular sparkles, the rim of the field of view) are scored over the pixels
// valid in both windows, with the sums computed for that pair (partial_score). On clinical video
// most windows of a coarse pyramid level touch a sparkle, so that path is vectorised as tightly
// as the full one: the masks are all-bits-set / zero int16 lanes, one AND per image keeps the
// joint pixels, the plain sums accumulate in int16 lanes and only the three products need
// multiply-adds. Every kernel sums integers, so all of them give the same scores bit for bit.
#include "plugins/ncc/ncc_matcher.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "plugins/ncc/ncc_kernels.hpp"

#if defined(__x86_64__) && defined(__GNUC__)
#include <emmintrin.h>
#define QDSLAM_NCC_X86 1
#endif

namespace qdslam {
namespace {

using ncc_kernels::JointSums;
using ncc_kernels::kMaxVectorWindow;
using ncc_kernels::kPixelPadding;

// One image prepared for scoring windows centred at its pixels.
struct PreparedImage {
  int width = 0, height = 0;
  std::vector<std::int16_t> pixels;  // row-major copy (+ kPixelPadding), int16 so that the dot product vectorises
  std::vector<std::int32_t> sum;     // window sum per centre pixel
  std::vector<float> inv_norm;       // 1 / sqrt(n * sum(I^2) - sum(I)^2); 0 = no fully valid window here
  // Per centre pixel: 0 = every pixel of the window valid (the fast path), kUnscorable = centre
  // invalid or more invalid pixels than allowed, else partial (some invalid pixels).
  std::vector<std::uint8_t> state;
  // With a mask: per pixel -1 (all bits set) = usable, 0 = masked (int16, + kPixelPadding), so that
  // an AND keeps a partial window's usable pixels. Empty without a mask (every pixel usable).
  std::vector<std::int16_t> keep;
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
  // its copy would only cost a pass and 2 bytes per pixel.
  if (!valid.empty() && cv::countNonZero(valid) < valid.rows * valid.cols) {
    p.keep.assign(w * h + kPixelPadding, 0);
    for (std::size_t y = 0; y < h; ++y) {
      const std::uint8_t* m = valid.ptr<std::uint8_t>(static_cast<int>(y));
      for (std::size_t x = 0; x < w; ++x) p.keep[y * w + x] = m[x] != 0 ? -1 : 0;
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

// Portable loops (any window width). `ka`, `kb`: keep masks (-1 / 0); a mask may be one row of -1
// read with stride 0 when that image has none. Strides per buffer.
std::int32_t window_dot_portable(const std::int16_t* pa, const std::int16_t* pb, int stride_a, int stride_b, int n) {
  std::int32_t dot = 0;
  for (int y = 0; y < n; ++y, pa += stride_a, pb += stride_b)
    for (int x = 0; x < n; ++x) dot += static_cast<std::int32_t>(pa[x]) * static_cast<std::int32_t>(pb[x]);
  return dot;
}

JointSums joint_sums_portable(const std::int16_t* pa, const std::int16_t* ka, const std::int16_t* pb,
                              const std::int16_t* kb, int stride_a, int stride_ka, int stride_b, int stride_kb, int n) {
  JointSums j;
  for (int y = 0; y < n; ++y, pa += stride_a, ka += stride_ka, pb += stride_b, kb += stride_kb)
    for (int x = 0; x < n; ++x) {
      if (ka[x] == 0 || kb[x] == 0) continue;
      const std::int64_t va = pa[x], vb = pb[x];
      ++j.cnt;
      j.s1 += va;
      j.s2 += vb;
      j.q1 += va * va;
      j.q2 += vb * vb;
      j.x12 += va * vb;
    }
  return j;
}

#ifdef QDSLAM_NCC_X86
// SSE2's 8 int16 lanes (every x86-64 CPU) for the kernels of ncc_kernels.hpp.
struct Sse2 {
  using V = __m128i;
  static constexpr int kLanes = 8;
  static V load(const std::int16_t* p) { return _mm_loadu_si128(reinterpret_cast<const __m128i*>(p)); }
  static V zero() { return _mm_setzero_si128(); }
  static V ones16() { return _mm_set1_epi16(1); }
  static V and_(V a, V b) { return _mm_and_si128(a, b); }
  static V add16(V a, V b) { return _mm_add_epi16(a, b); }
  static V sub16(V a, V b) { return _mm_sub_epi16(a, b); }
  static V add32(V a, V b) { return _mm_add_epi32(a, b); }
  static V madd(V a, V b) { return _mm_madd_epi16(a, b); }
  static std::int32_t total(V v) {
    v = _mm_add_epi32(v, _mm_shuffle_epi32(v, _MM_SHUFFLE(1, 0, 3, 2)));
    v = _mm_add_epi32(v, _mm_shuffle_epi32(v, _MM_SHUFFLE(2, 3, 0, 1)));
    return _mm_cvtsi128_si32(v);
  }
  // Lanes 0 .. k-1 all bits set (k in 1..kLanes): the last block of a window row, whose other
  // lanes belong to the next columns (or to the padding after the last row).
  static V head(int k) {
    alignas(16) std::int16_t m[kLanes];
    for (int i = 0; i < kLanes; ++i) m[i] = static_cast<std::int16_t>(i < k ? -1 : 0);
    return _mm_load_si128(reinterpret_cast<const __m128i*>(m));
  }
};

std::int32_t window_dot_sse2(const std::int16_t* pa, const std::int16_t* pb, int stride_a, int stride_b, int n) {
  switch ((n + 7) / 8) {
    case 1:
      return ncc_kernels::window_dot<Sse2, 1>(pa, pb, stride_a, stride_b, n);
    case 2:
      return ncc_kernels::window_dot<Sse2, 2>(pa, pb, stride_a, stride_b, n);
    case 3:
      return ncc_kernels::window_dot<Sse2, 3>(pa, pb, stride_a, stride_b, n);
    case 4:
      return ncc_kernels::window_dot<Sse2, 4>(pa, pb, stride_a, stride_b, n);
    default:
      return window_dot_portable(pa, pb, stride_a, stride_b, n);
  }
}

JointSums joint_sums_sse2(const std::int16_t* pa, const std::int16_t* ka, const std::int16_t* pb,
                          const std::int16_t* kb, int sa, int ska, int sb, int skb, int n) {
  switch ((n + 7) / 8) {
    case 1:
      return ncc_kernels::joint_sums<Sse2, 1>(pa, ka, pb, kb, sa, ska, sb, skb, n);
    case 2:
      return ncc_kernels::joint_sums<Sse2, 2>(pa, ka, pb, kb, sa, ska, sb, skb, n);
    case 3:
      return ncc_kernels::joint_sums<Sse2, 3>(pa, ka, pb, kb, sa, ska, sb, skb, n);
    case 4:
      return ncc_kernels::joint_sums<Sse2, 4>(pa, ka, pb, kb, sa, ska, sb, skb, n);
    default:
      return joint_sums_portable(pa, ka, pb, kb, sa, ska, sb, skb, n);
  }
}

#endif

// The kernels one matcher uses, chosen once (NccKernel, and the CPU for kAuto).
struct Kernels {
  std::int32_t (*dot)(const std::int16_t*, const std::int16_t*, int, int, int) = window_dot_portable;
  JointSums (*joint)(const std::int16_t*, const std::int16_t*, const std::int16_t*, const std::int16_t*, int, int, int,
                     int, int) = joint_sums_portable;
};

// For windows `window` wide. The vector kernels take windows up to kMaxVectorWindow wide, and a
// matcher's window is fixed: wider ones get the portable loops here, not a test per score.
Kernels choose_kernels(NccKernel kernel, int window) {
  Kernels k;
#ifdef QDSLAM_NCC_X86
  if (window > kMaxVectorWindow) return k;
  if (kernel == NccKernel::kAuto && __builtin_cpu_supports("avx2")) {
    k.dot = ncc_kernels::window_dot_avx2;
    k.joint = ncc_kernels::joint_sums_avx2;
  } else if (kernel != NccKernel::kPortable) {
    k.dot = window_dot_sse2;
    k.joint = joint_sums_sse2;
  }
#else
  (void)kernel;
  (void)window;
#endif
  return k;
}

class NccPairMatcher final : public PairMatcher {
 public:
  NccPairMatcher(PreparedImage first, PreparedImage second, const NccOptions& o)
      : a_(std::move(first)),
        b_(std::move(second)),
        n_(o.window),
        r_(o.window / 2),
        min_joint_(static_cast<int>(std::ceil((1.0 - o.max_invalid_fraction) * o.window * o.window))),
        min_var_n2_(o.min_std * o.min_std),
        all_kept_(static_cast<std::size_t>(std::max(kMaxVectorWindow, o.window)) + kPixelPadding, -1),
        kernels_(choose_kernels(o.kernel, o.window)) {}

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
    const std::int32_t dot = kernels_.dot(pa, pb, a_.width, b_.width, n_);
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
    // An image without a mask reads one row of kept lanes for every row.
    const std::int16_t* ka = a_.keep.empty() ? all_kept_.data() : &a_.keep[ia];
    const std::int16_t* kb = b_.keep.empty() ? all_kept_.data() : &b_.keep[ib];
    const int ska = a_.keep.empty() ? 0 : a_.width, skb = b_.keep.empty() ? 0 : b_.width;
    const JointSums j = kernels_.joint(&a_.pixels[ia], ka, &b_.pixels[ib], kb, a_.width, ska, b_.width, skb, n_);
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
  std::vector<std::int16_t> all_kept_;  // the keep row of an image without a mask (read with stride 0)
  Kernels kernels_;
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
