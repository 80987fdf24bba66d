// FAST-9 with non-maximum suppression in vector lanes (see fast.hpp).
#include "core/features/fast.hpp"

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

constexpr int kRadius = 3;
constexpr int kLanes = 32;  // pixels per vector: one AVX2 register, two SSE2 ones

// GCC's generic vectors: the compiler picks the instructions for each clone below. The helpers
// taking and returning them are always inlined, so the AVX calling convention they would change
// (-Wpsabi) never applies.
#pragma GCC diagnostic ignored "-Wpsabi"
using Bytes = std::uint8_t __attribute__((vector_size(kLanes)));

// On x86-64 the row functions are compiled twice, for AVX2 and for the baseline, and the loader
// picks one for the CPU; elsewhere once, for the build's target. Not under the sanitizers: the
// loader runs the clones' resolver before the sanitizer runtime is up, and the TSan build's
// test programs crashed there on start.
#if defined(__x86_64__) && !defined(__SANITIZE_THREAD__) && !defined(__SANITIZE_ADDRESS__)
#define QDSLAM_FAST_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define QDSLAM_FAST_CLONES
#endif

// The circle in order around the centre, as (dx, dy).
constexpr std::array<std::array<int, 2>, 16> kCircle{{{0, 3},
                                                      {1, 3},
                                                      {2, 2},
                                                      {3, 1},
                                                      {3, 0},
                                                      {3, -1},
                                                      {2, -2},
                                                      {1, -3},
                                                      {0, -3},
                                                      {-1, -3},
                                                      {-2, -2},
                                                      {-3, -1},
                                                      {-3, 0},
                                                      {-3, 1},
                                                      {-2, 2},
                                                      {-1, 3}}};

[[gnu::always_inline]] inline Bytes load(const std::uint8_t* p) {
  Bytes v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
[[gnu::always_inline]] inline void store(std::uint8_t* p, Bytes v) { std::memcpy(p, &v, sizeof v); }
[[gnu::always_inline]] inline Bytes vmin(Bytes a, Bytes b) { return a < b ? a : b; }
[[gnu::always_inline]] inline Bytes vmax(Bytes a, Bytes b) { return a > b ? a : b; }
// a - b saturated at 0.
[[gnu::always_inline]] inline Bytes subs(Bytes a, Bytes b) { return a - vmin(a, b); }
[[gnu::always_inline]] inline bool any(Bytes v) {
  std::uint64_t w[kLanes / 8];
  std::memcpy(w, &v, sizeof w);
  std::uint64_t o = 0;
  for (std::uint64_t x : w) o |= x;
  return o != 0;
}

// The largest, over the 16 arcs of 9 consecutive values, of the arc's smallest value: minima of
// runs of 2, 4, 8, then 9.
template <class T, class Min, class Max>
[[gnu::always_inline]] inline T best_arc(const T (&d)[16], Min mn, Max mx, T zero) {
  T m2[16], m4[16];
  for (int k = 0; k < 16; ++k) m2[k] = mn(d[k], d[(k + 1) & 15]);
  for (int k = 0; k < 16; ++k) m4[k] = mn(m2[k], m2[(k + 2) & 15]);
  T best = zero;
  for (int k = 0; k < 16; ++k) best = mx(best, mn(mn(m4[k], m4[(k + 4) & 15]), d[(k + 8) & 15]));
  return best;
}

// The score of one pixel (0 when it is not a corner): scalar, for rows narrower than a vector.
int score_at(const std::uint8_t* p, const std::array<std::ptrdiff_t, 16>& off, int threshold) {
  int bright[16], dark[16];
  for (int k = 0; k < 16; ++k) {
    const int d = p[off[static_cast<std::size_t>(k)]] - p[0];
    bright[k] = std::max(d, 0);
    dark[k] = std::max(-d, 0);
  }
  const auto mn = [](int a, int b) { return std::min(a, b); };
  const auto mx = [](int a, int b) { return std::max(a, b); };
  const int s = std::max(best_arc(bright, mn, mx, 0), best_arc(dark, mn, mx, 0));
  return s > threshold ? s - 1 : 0;
}

// Scores of row `row`'s pixels x in [3, cols - 3) into score[x]; the caller zeroes the rest.
QDSLAM_FAST_CLONES void score_row(const std::uint8_t* row, const std::array<std::ptrdiff_t, 16>& off, int cols,
                                  int threshold, std::uint8_t* score) {
  const int begin = kRadius, end = cols - kRadius;
  if (end - begin < kLanes) {
    for (int x = begin; x < end; ++x) score[x] = static_cast<std::uint8_t>(score_at(row + x, off, threshold));
    return;
  }
  const Bytes t = Bytes{} + static_cast<std::uint8_t>(threshold);
  const Bytes one = Bytes{} + 1;
  const auto mn = [](Bytes a, Bytes b) { return vmin(a, b); };
  const auto mx = [](Bytes a, Bytes b) { return vmax(a, b); };
  for (int x = begin;; x += kLanes) {
    // The last block overlaps the previous one rather than running past the row's end.
    const int at = std::min(x, end - kLanes);
    const std::uint8_t* p = row + at;
    const Bytes c = load(p);
    // An arc of 9 holds two neighbouring compass points (circle pixels 0, 4, 8, 12): a block with
    // no pixel whose two neighbouring compass points are both beyond the threshold on one side
    // holds no corner (most blocks of smooth tissue end here, after four loads).
    Bytes beyond[4];
    for (int q = 0; q < 4; ++q) {
      const Bytes v = load(p + off[static_cast<std::size_t>(4 * q)]);
      const Bytes brighter = Bytes{} + 1, darker = Bytes{} + 2;        // the two sides' bits
      beyond[q] = reinterpret_cast<Bytes>(subs(v, c) > t) & brighter;  // NOLINT: a lane mask
      beyond[q] |= reinterpret_cast<Bytes>(subs(c, v) > t) & darker;   // NOLINT: a lane mask
    }
    const Bytes pairs =
        (beyond[0] & beyond[1]) | (beyond[1] & beyond[2]) | (beyond[2] & beyond[3]) | (beyond[3] & beyond[0]);
    if (!any(pairs)) {
      store(score + at, Bytes{});
    } else {
      Bytes bright[16], dark[16];
      for (int k = 0; k < 16; ++k) {
        const Bytes v = load(p + off[static_cast<std::size_t>(k)]);
        bright[k] = subs(v, c);
        dark[k] = subs(c, v);
      }
      const Bytes s = vmax(best_arc(bright, mn, mx, Bytes{}), best_arc(dark, mn, mx, Bytes{}));
      store(score + at, (s - one) & reinterpret_cast<Bytes>(s > t));  // NOLINT: a lane mask of 0 / 0xff
    }
    if (at + kLanes >= end) break;
  }
}

// Corners of the middle row: scores above all eight neighbours'. `rows` are the score rows above,
// at and below, zero outside [3, cols - 3) and readable from index -1 to cols + kLanes.
QDSLAM_FAST_CLONES void suppress_row(const std::uint8_t* above, const std::uint8_t* at, const std::uint8_t* below,
                                     int cols, int y, std::vector<cv::KeyPoint>& out) {
  for (int x = kRadius; x < cols - kRadius; x += kLanes) {
    const Bytes c = load(at + x);
    if (!any(c)) continue;
    const Bytes n =
        vmax(vmax(vmax(load(at + x - 1), load(at + x + 1)), vmax(load(above + x - 1), load(above + x))),
             vmax(vmax(load(above + x + 1), load(below + x - 1)), vmax(load(below + x), load(below + x + 1))));
    const Bytes keep = reinterpret_cast<Bytes>(c > n);  // NOLINT: a lane mask
    if (!any(keep)) continue;
    std::uint8_t lanes[kLanes];
    store(lanes, keep);
    const int n_lanes = std::min(kLanes, cols - kRadius - x);
    for (int i = 0; i < n_lanes; ++i)
      if (lanes[i])
        out.emplace_back(static_cast<float>(x + i), static_cast<float>(y), 7.f, -1.f, static_cast<float>(at[x + i]));
  }
}

}  // namespace

void detect_fast(const cv::Mat& img, int threshold, std::vector<cv::KeyPoint>& keypoints) {
  keypoints.clear();
  if (img.empty()) return;
  if (img.type() != CV_8UC1)
    throw InputError("FAST: expected an 8-bit single-channel image, got type " + std::to_string(img.type()));
  threshold = std::clamp(threshold, 0, 255);
  const int rows = img.rows, cols = img.cols;
  if (rows < 2 * kRadius + 1 || cols < 2 * kRadius + 1) return;
  std::array<std::ptrdiff_t, 16> off{};
  for (std::size_t k = 0; k < 16; ++k)
    off[k] = kCircle[k][0] + kCircle[k][1] * static_cast<std::ptrdiff_t>(img.step[0]);
  // Three score rows in turn, each with a zero lane before it and room for a vector past its end.
  const std::size_t width = static_cast<std::size_t>(cols) + 2 * kLanes;
  std::vector<std::uint8_t> buffer(3 * width, 0);
  auto score_of = [&](int y) { return buffer.data() + static_cast<std::size_t>(y % 3) * width + kLanes; };
  for (int y = kRadius; y <= rows - kRadius; ++y) {
    std::uint8_t* s = score_of(y);
    std::fill(s, s + cols, std::uint8_t{0});
    if (y < rows - kRadius) score_row(img.ptr<std::uint8_t>(y), off, cols, threshold, s);
    if (y - 1 >= kRadius) suppress_row(score_of(y - 2), score_of(y - 1), s, cols, y - 1, keypoints);
  }
}

}  // namespace qdslam
