// Frame pre-processing: specular mask (HSV thresholds), green/blue monochrome and the endoscope's
// field-of-view mask.
#include "core/image/preprocess.hpp"

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/base/config.hpp"
#include "core/base/error.hpp"

namespace qdslam {
namespace {

// The colour pass over one BGR row: V = max(B, G, R) compared with the field of view's dark
// threshold (`bright`: 255 where V > dark_threshold, the field of view's input, so that V itself is never
// stored and read again), the specular test on V and on
// OpenCV's rounded HSV saturation S = 255 (V - min) / V, i.e. V >= v_min and
// 510 (V - min) < (2 s_max + 1) V or V = min (S = 0, black included), and the green/blue grey (G + B + 1) / 2. Returns
// the darkest V of the row and sets `any_specular` when a pixel passed. Sixteen pixels at a time with OpenCV's
// universal intrinsics (SSE2 / NEON; the build's baseline), the row's tail scalar. In 16-bit lanes
// the saturation test reads 255 (V - min) < s_max V + ceil(V / 2): both sides stay below 2^16, and
// since 2 s_max + 1 is odd, halving the right-hand side and rounding up keeps the strict inequality.
uchar colour_row(const uchar* __restrict in, int cols, int s_max, int v_min, int dark_threshold, uchar* __restrict gray,
                 uchar* __restrict mask, uchar* __restrict bright, bool& any_specular) {
  int x = 0;
  uchar darkest = 255;
#if CV_SIMD128
  const cv::v_uint16x8 vmin16 = cv::v_setall_u16(static_cast<ushort>(v_min));
  const cv::v_uint16x8 smax16 = cv::v_setall_u16(static_cast<ushort>(s_max));
  const cv::v_uint16x8 k255 = cv::v_setall_u16(255), one = cv::v_setall_u16(1), zero = cv::v_setzero_u16();
  const cv::v_uint8x16 vdark = cv::v_setall_u8(static_cast<uchar>(dark_threshold));
  cv::v_uint8x16 dark = cv::v_setall_u8(255), found = cv::v_setzero_u8();
  const auto specular = [&](const cv::v_uint16x8& v, const cv::v_uint16x8& d) {
    const cv::v_uint16x8 rhs = cv::v_mul_wrap(smax16, v) + ((v + one) >> 1);
    return (v >= vmin16) & ((cv::v_mul_wrap(d, k255) < rhs) | (d == zero));
  };
  for (; x + 16 <= cols; x += 16) {
    cv::v_uint8x16 b, g, r;
    cv::v_load_deinterleave(in + 3 * x, b, g, r);
    const cv::v_uint8x16 hi = cv::v_max(b, cv::v_max(g, r)), lo = cv::v_min(b, cv::v_min(g, r));
    cv::v_store(bright + x, hi > vdark);
    dark = cv::v_min(dark, hi);
    cv::v_uint16x8 b0, b1, g0, g1, v0, v1, d0, d1;
    cv::v_expand(b, b0, b1);
    cv::v_expand(g, g0, g1);
    cv::v_store(gray + x, cv::v_rshr_pack<1>(b0 + g0, b1 + g1));
    cv::v_expand(hi, v0, v1);
    cv::v_expand(hi - lo, d0, d1);
    const cv::v_uint8x16 m = cv::v_pack(specular(v0, d0), specular(v1, d1));
    cv::v_store(mask + x, m);
    found = found | m;
  }
  darkest = cv::v_reduce_min(dark);
  if (cv::v_check_any(cv::v_reinterpret_as_s8(found))) any_specular = true;
#endif
  const int s_max2 = 2 * s_max + 1;
  for (; x < cols; ++x) {
    const int b = in[3 * x], gr = in[3 * x + 1], r = in[3 * x + 2];
    const int hi = std::max(b, std::max(gr, r)), lo = std::min(b, std::min(gr, r));
    bright[x] = hi > dark_threshold ? 255 : 0;
    darkest = std::min(darkest, static_cast<uchar>(hi));
    const bool spec = hi >= v_min && (510 * (hi - lo) < s_max2 * hi || hi == lo);
    mask[x] = spec ? 255 : 0;
    any_specular = any_specular || spec;
    gray[x] = static_cast<uchar>((b + gr + 1) >> 1);
  }
  return darkest;
}

// Disc of the given radius (px); empty for radius 0.
cv::Mat disc(int radius) {
  if (radius <= 0) return {};
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
}

std::string describe(const cv::Mat& image) {
  return cv::typeToString(image.type()) + " " + std::to_string(image.cols) + "x" + std::to_string(image.rows);
}

void require_bgr(const cv::Mat& bgr, const char* who) {
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    throw InputError(std::string(who) + ": expected a non-empty CV_8UC3 (BGR) image, got " +
                     (bgr.empty() ? std::string("an empty image") : describe(bgr)));
  }
}

// What process() and densification_masks() accept: 8-bit grey, BGR or BGRA.
void require_frame(const cv::Mat& image) {
  if (image.empty()) throw InputError("Preprocessor: received an empty image");
  if (image.depth() != CV_8U) {
    throw InputError("Preprocessor: expected an 8-bit image, received " + describe(image));
  }
  const int channels = image.channels();
  if (channels != 1 && channels != 3 && channels != 4) {
    throw InputError("Preprocessor: expected 1 (grey), 3 (BGR) or 4 (BGRA) channels, received " + describe(image));
  }
}

// view & ~excluded in one pass, into a new buffer (no temporary for ~excluded).
cv::Mat view_without(const cv::Mat& view, const cv::Mat& excluded) {
  cv::Mat valid(view.size(), CV_8UC1);
  const int rows = valid.rows, cols = valid.cols;  // not reloaded per byte stored
  for (int y = 0; y < rows; ++y) {
    const uchar* __restrict f = view.ptr<uchar>(y);
    const uchar* __restrict m = excluded.ptr<uchar>(y);
    uchar* __restrict v = valid.ptr<uchar>(y);
    for (int x = 0; x < cols; ++x) v[x] = static_cast<uchar>(f[x] & ~m[x]);
  }
  return valid;
}

}  // namespace

cv::Mat green_blue_gray(const cv::Mat& bgr) {
  require_bgr(bgr, "green_blue_gray");
  cv::Mat gray(bgr.size(), CV_8UC1);
  const int rows = bgr.rows, cols = bgr.cols;
  for (int y = 0; y < rows; ++y) {
    const uchar* __restrict in = bgr.ptr<uchar>(y);
    uchar* __restrict out = gray.ptr<uchar>(y);
    for (int x = 0; x < cols; ++x) {
      out[x] = static_cast<uchar>((in[3 * x] + in[3 * x + 1] + 1) >> 1);
    }
  }
  return gray;
}

cv::Mat specular_highlights(const cv::Mat& bgr, int max_saturation, int min_value) {
  require_bgr(bgr, "specular_highlights");
  cv::Mat hsv, mask;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  cv::inRange(hsv, cv::Scalar(0, 0, min_value), cv::Scalar(255, max_saturation, 255), mask);
  return mask;
}

namespace {

// morphology_near_edges into `image` itself: every block the kernel reads is copied into the mosaic
// before any result is written back.
void filter_near_edges(cv::Mat& image, int op, const cv::Mat& kernel) {
  if (image.empty() || image.type() != CV_8UC1)
    throw InputError("morphology_near_edges: expected a non-empty CV_8UC1 image, got " +
                     (image.empty() ? std::string("an empty image") : describe(image)));
  if (op != cv::MORPH_ERODE && op != cv::MORPH_DILATE)
    throw InputError("morphology_near_edges: op must be cv::MORPH_ERODE or cv::MORPH_DILATE, got " +
                     std::to_string(op));
  if (kernel.empty()) return;
  if (kernel.cols % 2 == 0 || kernel.rows % 2 == 0)
    throw InputError("morphology_near_edges: the kernel must be of odd size (its anchor is its centre), got " +
                     std::to_string(kernel.cols) + "x" + std::to_string(kernel.rows));
  // Tiles of 32x32 pixels are computed or copied; whether a tile's neighbourhood within the
  // kernel's reach holds one value is read from the smallest and largest value of 8x8 cells (a
  // neighbourhood of whole tiles would count three times the tiles along an edge).
  constexpr int kTile = 32, kCell = 8;
  const int rows = image.rows, cols = image.cols;
  const int rx = kernel.cols / 2, ry = kernel.rows / 2;
  const int cells_x = (cols + kCell - 1) / kCell, cells_y = (rows + kCell - 1) / kCell;
  std::vector<uchar> lo(static_cast<std::size_t>(cells_x * cells_y)), hi(lo.size());
  std::vector<uchar> col_lo(static_cast<std::size_t>(cols)), col_hi(col_lo.size());
  for (int cy = 0; cy < cells_y; ++cy) {
    std::fill(col_lo.begin(), col_lo.end(), uchar{255});
    std::fill(col_hi.begin(), col_hi.end(), uchar{0});
    for (int y = cy * kCell; y < std::min(rows, (cy + 1) * kCell); ++y) {
      const uchar* __restrict p = image.ptr<uchar>(y);
      uchar* __restrict l = col_lo.data();
      uchar* __restrict h = col_hi.data();
      int x = 0;
#if CV_SIMD128
      for (; x + 16 <= cols; x += 16) {
        const cv::v_uint8x16 v = cv::v_load(p + x);
        cv::v_store(l + x, cv::v_min(cv::v_load(l + x), v));
        cv::v_store(h + x, cv::v_max(cv::v_load(h + x), v));
      }
#endif
      for (; x < cols; ++x) {
        l[x] = std::min(l[x], p[x]);
        h[x] = std::max(h[x], p[x]);
      }
    }
    for (int cx = 0; cx < cells_x; ++cx) {
      uchar l = 255, h = 0;
      for (int x = cx * kCell; x < std::min(cols, (cx + 1) * kCell); ++x) {
        l = std::min(l, col_lo[static_cast<std::size_t>(x)]);
        h = std::max(h, col_hi[static_cast<std::size_t>(x)]);
      }
      lo[static_cast<std::size_t>(cy * cells_x + cx)] = l;
      hi[static_cast<std::size_t>(cy * cells_x + cx)] = h;
    }
  }
  // A tile whose neighbourhood holds one value keeps it (the border outside the image never
  // changes an erosion or dilation). The others are copied with the margin the kernel reads into
  // blocks of one mosaic, computed by one OpenCV call (a call per tile would cost more in setting
  // up OpenCV's filter than in filtering) and copied back. A block's margin outside the image
  // holds the border value OpenCV assumes there.
  std::vector<cv::Rect> mixed;
  for (int y0 = 0; y0 < rows; y0 += kTile) {
    const int y1 = std::min(rows, y0 + kTile);
    const int cy0 = std::max(0, y0 - ry) / kCell, cy1 = std::min(rows - 1, y1 - 1 + ry) / kCell;
    for (int x0 = 0; x0 < cols; x0 += kTile) {
      const int x1 = std::min(cols, x0 + kTile);
      const int cx0 = std::max(0, x0 - rx) / kCell, cx1 = std::min(cols - 1, x1 - 1 + rx) / kCell;
      uchar l = 255, h = 0;
      for (int cy = cy0; cy <= cy1; ++cy)
        for (int cx = cx0; cx <= cx1; ++cx) {
          l = std::min(l, lo[static_cast<std::size_t>(cy * cells_x + cx)]);
          h = std::max(h, hi[static_cast<std::size_t>(cy * cells_x + cx)]);
        }
      if (l != h) mixed.emplace_back(x0, y0, x1 - x0, y1 - y0);
    }
  }
  if (mixed.empty()) return;
  // Blocks side by side in rows of about 2048 pixels: OpenCV filters row by row, so a mosaic one
  // block wide would cost more per row than it filters.
  const int block_w = kTile + 2 * rx, block_h = kTile + 2 * ry;
  const int per_row = std::max(1, 2048 / block_w);
  const int n = static_cast<int>(mixed.size());
  const int mosaic_rows = (n + per_row - 1) / per_row;
  const uchar border = op == cv::MORPH_ERODE ? 255 : 0;
  cv::Mat mosaic(block_h * mosaic_rows, block_w * std::min(n, per_row), CV_8UC1, cv::Scalar(border));
  auto block_at = [&](int i) { return cv::Point((i % per_row) * block_w, (i / per_row) * block_h); };
  const cv::Rect frame(0, 0, cols, rows);
  for (int i = 0; i < n; ++i) {
    const cv::Rect& t = mixed[static_cast<std::size_t>(i)];
    const cv::Rect grown = cv::Rect(t.x - rx, t.y - ry, block_w, block_h) & frame;
    const cv::Point at = block_at(i) + (grown.tl() - cv::Point(t.x - rx, t.y - ry));
    image(grown).copyTo(mosaic(cv::Rect(at, grown.size())));
  }
  // In place by running maxima of rows (dilate_in_place(): OpenCV's result, a fraction of its
  // cost for a disc). An erosion is the dilation of the complement: the minimum over the kernel
  // is the complement of the complement's maximum, and the margin an erosion reads as 255 becomes
  // the 0 a dilation reads outside the image.
  if (op == cv::MORPH_ERODE) cv::bitwise_not(mosaic, mosaic);
  dilate_in_place(mosaic, kernel);
  if (op == cv::MORPH_ERODE) cv::bitwise_not(mosaic, mosaic);
  for (int i = 0; i < n; ++i) {
    const cv::Rect& t = mixed[static_cast<std::size_t>(i)];
    mosaic(cv::Rect(block_at(i) + cv::Point(rx, ry), t.size())).copyTo(image(t));
  }
}

// The field of view from the mask of pixels brighter than the dark threshold (see
// field_of_view_mask), not yet eroded.
cv::Mat fov_from_bright(const cv::Mat& bright) {
  // The outer borders of the bright regions; filling the one that encloses the most area gives the
  // largest region with its holes filled in one step (and is ~50x faster than labelling with stats).
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(bright, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  cv::Mat fov = cv::Mat::zeros(bright.size(), CV_8UC1);
  if (contours.empty()) return fov;  // all dark: nothing is in view
  size_t best = 0;
  double best_area = -1.0;
  for (size_t i = 0; i < contours.size(); ++i) {
    const double area = cv::contourArea(contours[i]);
    if (area > best_area) {
      best_area = area;
      best = i;
    }
  }
  cv::drawContours(fov, contours, static_cast<int>(best), cv::Scalar(255), cv::FILLED, cv::LINE_8);
  return fov;
}

}  // namespace

namespace {

// On x86-64 compiled for AVX2 and for the baseline, the loader picking one for the CPU (as FAST's
// rows, core/features/fast.cpp; not under the sanitizers, whose runtime is not up when the
// loader runs the resolver). GCC's generic vectors of 32 bytes: one AVX2 register, two SSE2 ones.
#if defined(__x86_64__) && !defined(__SANITIZE_THREAD__) && !defined(__SANITIZE_ADDRESS__)
#define QDSLAM_ROW_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define QDSLAM_ROW_CLONES
#endif
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"
using Bytes32 = std::uint8_t __attribute__((vector_size(32)));

// out[x] = max(a[x], b[x]) for x in [0, n); out may be a or b.
QDSLAM_ROW_CLONES void max_of_rows(const uchar* a, const uchar* b, uchar* out, int n) {
  int x = 0;
  for (; x + 32 <= n; x += 32) {
    Bytes32 va, vb;
    std::memcpy(&va, a + x, sizeof va);
    std::memcpy(&vb, b + x, sizeof vb);
    const Bytes32 m = va > vb ? va : vb;
    std::memcpy(out + x, &m, sizeof m);
  }
  for (; x < n; ++x) out[x] = std::max(a[x], b[x]);
}
#pragma GCC diagnostic pop

}  // namespace

void dilate_in_place(cv::Mat& image, const cv::Mat& kernel) {
  if (image.empty() || image.type() != CV_8UC1)
    throw InputError("dilate_in_place: expected a non-empty CV_8UC1 image, got " +
                     (image.empty() ? std::string("an empty image") : describe(image)));
  if (kernel.empty()) return;
  if (kernel.cols % 2 == 0 || kernel.rows % 2 == 0)
    throw InputError("dilate_in_place: the kernel must be of odd size (its anchor is its centre), got " +
                     std::to_string(kernel.cols) + "x" + std::to_string(kernel.rows));
  // Each kernel row's half width (-1: an empty row), if every row is one run centred on the
  // middle column.
  const int ry = kernel.rows / 2, cx = kernel.cols / 2;
  std::vector<int> half(static_cast<std::size_t>(kernel.rows), -1);
  int radius = 0;
  bool runs = kernel.type() == CV_8UC1;
  for (int r = 0; runs && r < kernel.rows; ++r) {
    const uchar* k = kernel.ptr<uchar>(r);
    int first = -1, last = -1, count = 0;
    for (int c = 0; c < kernel.cols; ++c)
      if (k[c]) {
        if (first < 0) first = c;
        last = c;
        ++count;
      }
    if (count == 0) continue;
    if (count != last - first + 1 || first + last != 2 * cx) runs = false;
    half[static_cast<std::size_t>(r)] = cx - first;
    radius = std::max(radius, cx - first);
  }
  if (!runs) {
    cv::Mat own = image.clone(), out;  // a copy of the view: filtered as an image of its own
    cv::dilate(own, out, kernel);
    out.copyTo(image);
    return;
  }
  // A ring of the last 2 ry + 1 source rows, each as its running maxima of radius 0..radius, with
  // a zero on either side (beyond the image nothing counts). In place: output row y is written
  // once source rows up to y + ry are in the ring, and each source row is read only once.
  const int rows = image.rows, cols = image.cols;
  const int ring = 2 * ry + 1, levels = radius + 1, stride = cols + 2;
  std::vector<uchar> buffer(
      static_cast<std::size_t>(ring) * static_cast<std::size_t>(levels) * static_cast<std::size_t>(stride), 0);
  auto maxima = [&](int source_row, int k) {
    return buffer.data() +
           (static_cast<std::size_t>(source_row % ring) * static_cast<std::size_t>(levels) +
            static_cast<std::size_t>(k)) *
               static_cast<std::size_t>(stride) +
           1;
  };
  for (int y = 0; y < rows + ry; ++y) {
    if (y < rows) {
      uchar* h0 = maxima(y, 0);
      std::memcpy(h0, image.ptr<uchar>(y), static_cast<std::size_t>(cols));
      if (radius >= 1) {
        uchar* h1 = maxima(y, 1);
        max_of_rows(h0 - 1, h0, h1, cols);
        max_of_rows(h1, h0 + 1, h1, cols);
      }
      // Radius k from radius k - 1 at x - 1 and x + 1: [x - k, x + k - 2] and [x - k + 2, x + k].
      for (int k = 2; k <= radius; ++k) {
        const uchar* prev = maxima(y, k - 1);
        max_of_rows(prev - 1, prev + 1, maxima(y, k), cols);
      }
    }
    const int out_row = y - ry;
    if (out_row < 0) continue;
    uchar* out = image.ptr<uchar>(out_row);
    bool any = false;
    for (int r = 0; r < kernel.rows; ++r) {
      const int k = half[static_cast<std::size_t>(r)];
      const int source = out_row + r - ry;
      if (k < 0 || source < 0 || source >= rows) continue;
      const uchar* h = maxima(source, k);
      if (any) {
        max_of_rows(out, h, out, cols);
      } else {
        std::memcpy(out, h, static_cast<std::size_t>(cols));
        any = true;
      }
    }
    if (!any) std::memset(out, 0, static_cast<std::size_t>(cols));
  }
}

cv::Mat morphology_near_edges(const cv::Mat& image, int op, const cv::Mat& kernel) {
  cv::Mat out = image.clone();
  filter_near_edges(out, op, kernel);
  return out;
}

cv::Mat field_of_view_mask(const cv::Mat& brightness, int dark_threshold, int erosion_px) {
  if (brightness.empty() || brightness.type() != CV_8UC1) {
    throw InputError("field_of_view_mask: expected a non-empty CV_8UC1 brightness image, got " +
                     (brightness.empty() ? std::string("an empty image") : describe(brightness)));
  }
  cv::Mat fov = fov_from_bright(brightness > dark_threshold);
  if (erosion_px > 0) filter_near_edges(fov, cv::MORPH_ERODE, disc(erosion_px));
  return fov;
}

cv::Mat dense_highlight_mask(const cv::Mat& highlights, const cv::Rect& box, int halo_px) {
  cv::Mat out = highlights.clone();
  if (box.empty()) return out;
  const cv::Rect frame(0, 0, out.cols, out.rows);
  auto grow = [&](const cv::Rect& r, int by) { return cv::Rect(r.x - by, r.y - by, r.width + 2 * by, r.height + 2 * by) & frame; };
  // Every highlight grown by the halo (a sparkle's rim of a pixel or two).
  if (halo_px > 0) {
    cv::Mat region = out(grow(box, halo_px));
    dilate_in_place(region, disc(halo_px));
  }
  // A broad highlight's halo is wider (its lobe falls off below the saturation threshold over more
  // pixels, and blooms); unmasked, that rim moves with the light at the camera tip and is matched as
  // if it were texture. The broad ones are what survives an erosion by the halo (sparkles do not);
  // their cores are grown back by the halo plus the wider rim. Two dilations and an erosion over
  // the highlights' bounds, whatever their number: this runs on every frame.
  const int h = std::max(1, halo_px), rim = kBroadHighlightHalo * h;
  cv::Mat cores;
  cv::erode(highlights(box), cores, disc(h));
  const cv::Rect core_box = cv::boundingRect(cores);
  if (!core_box.empty()) {
    const cv::Rect in_box = grow(core_box + box.tl(), rim + h);
    cv::Mat local = cv::Mat::zeros(in_box.size(), CV_8UC1);
    const cv::Rect src = core_box + box.tl();
    cores(core_box).copyTo(local(src - in_box.tl()));
    // A square rim: separable, so its cost does not grow with the radius.
    cv::dilate(local, local, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * (rim + h) + 1, 2 * (rim + h) + 1)));
    cv::Mat region = out(in_box);
    cv::bitwise_or(region, local, region);
  }
  return out;
}

InstrumentMasks instrument_masks(const cv::Mat& bgr, int max_saturation, double min_area, int dilation_px,
                                 int grow_saturation) {
  const int step = kInstrumentStep;
  const int w = bgr.cols / step, h = bgr.rows / step;
  if (w < 3 || h < 3) return {};
  // grey: the strict bound (the regions' seeds). For the growth below, with it on: every sample's
  // max(B, G, R) and max - min (0 / 0 outside the value range), and a histogram of the saturation
  // of every kGrowHistogramStride-th sample in each direction (the median needs no more, and the
  // division only there).
  constexpr int kGrowHistogramStride = 4;
  const bool may_grow = grow_saturation > max_saturation;
  cv::Mat grey(h, w, CV_8UC1, cv::Scalar(0)), value, spread;
  if (may_grow) {
    value = cv::Mat(h, w, CV_8UC1, cv::Scalar(0));
    spread = cv::Mat(h, w, CV_8UC1, cv::Scalar(0));
  }
  std::array<int, 256> histogram{};
  int samples = 0;
  bool any = false;
  for (int y = 0; y < h; ++y) {
    const cv::Vec3b* row = bgr.ptr<cv::Vec3b>(y * step + step / 2);
    uchar* g = grey.ptr<uchar>(y);
    uchar* vp = may_grow ? value.ptr<uchar>(y) : nullptr;
    uchar* dp = may_grow ? spread.ptr<uchar>(y) : nullptr;
    const bool histogram_row = may_grow && y % kGrowHistogramStride == 0;
    for (int x = 0; x < w; ++x) {
      const cv::Vec3b& p = row[x * step + step / 2];
      const int mx = std::max({p[0], p[1], p[2]}), mn = std::min({p[0], p[1], p[2]});
      if (mx < kInstrumentMinValue || mx > kInstrumentMaxValue) continue;
      if (255 * (mx - mn) <= max_saturation * mx) {  // HSV saturation 255 (max - min) / max, in integers
        g[x] = 255;
        any = true;
      }
      if (!vp) continue;
      vp[x] = static_cast<uchar>(mx);
      dp[x] = static_cast<uchar>(mx - mn);
      if (histogram_row && x % kGrowHistogramStride == 0) {
        ++histogram[static_cast<std::size_t>(255 * (mx - mn) / mx)];
        ++samples;
      }
    }
  }
  if (!any) return {};
  // The growth's bound: grow_saturation, but at most kInstrumentGrowTissueShare of the frame's
  // median saturation. Smoke or haze desaturates the tissue too; a fixed bound would then grow the
  // instrument over it, a relative one does not grow at all.
  int median = 0;
  for (int acc = 0; median < 255 && 2 * (acc + histogram[static_cast<std::size_t>(median)]) < samples; ++median)
    acc += histogram[static_cast<std::size_t>(median)];
  const int grow_bound =
      std::min(grow_saturation, static_cast<int>(kInstrumentGrowTissueShare * static_cast<double>(median)));
  const bool grow = may_grow && samples > 0 && grow_bound > max_saturation;
  // Lone grey samples (a desaturated fleck of tissue, smoke thinning the colour) are opened away
  // before the regions are measured.
  cv::morphologyEx(grey, grey, cv::MORPH_OPEN, cv::Mat());
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(grey, labels, stats, centroids, 8, CV_32S);
  const double smallest = min_area * static_cast<double>(w) * static_cast<double>(h);
  cv::Mat keep(h, w, CV_8UC1, cv::Scalar(0));
  bool kept = false;
  for (int i = 1; i < n; ++i)
    if (stats.at<int>(i, cv::CC_STAT_AREA) >= smallest) {
      keep.setTo(255, labels == i);
      kept = true;
    }
  if (!kept) return {};
  // The grid of the grown mask (keep itself without growth).
  cv::Mat grown = keep;
  if (grow) {
    grown = keep.clone();
    // Hysteresis: the loose regions that hold a kept one. A thin part of an instrument (the jaws,
    // a narrow tip) takes up the colour of the tissue around it (reflections, and the chroma of
    // compressed video, subsampled 2x, bleeds into it) and misses the strict bound; connected to
    // the shaft, it is still the instrument. Tissue regions grey enough for the loose bound but
    // not touching an instrument stay out.
    cv::Mat loose(h, w, CV_8UC1, cv::Scalar(0)), loose_labels;
    for (int y = 0; y < h; ++y) {
      const uchar* vp = value.ptr<uchar>(y);
      const uchar* dp = spread.ptr<uchar>(y);
      const uchar* g = grey.ptr<uchar>(y);
      uchar* l = loose.ptr<uchar>(y);
      for (int x = 0; x < w; ++x)
        if (g[x] || (vp[x] != 0 && 255 * dp[x] <= grow_bound * vp[x])) l[x] = 255;
    }
    const int nl = cv::connectedComponents(loose, loose_labels, 8, CV_32S);
    std::vector<std::uint8_t> holds(static_cast<std::size_t>(nl), 0);
    for (int y = 0; y < h; ++y) {
      const uchar* k = keep.ptr<uchar>(y);
      const int* lab = loose_labels.ptr<int>(y);
      for (int x = 0; x < w; ++x)
        if (k[x] && lab[x] > 0) holds[static_cast<std::size_t>(lab[x])] = 1;
    }
    for (int y = 0; y < h; ++y) {
      uchar* k = grown.ptr<uchar>(y);
      const int* lab = loose_labels.ptr<int>(y);
      for (int x = 0; x < w; ++x)
        if (lab[x] > 0 && holds[static_cast<std::size_t>(lab[x])]) k[x] = 255;
    }
  }
  InstrumentMasks out;
  cv::resize(keep, out.strict, cv::Size(w * step, h * step), 0, 0, cv::INTER_NEAREST);
  if (out.strict.size() != bgr.size())
    cv::copyMakeBorder(out.strict, out.strict, 0, bgr.rows - out.strict.rows, 0, bgr.cols - out.strict.cols,
                       cv::BORDER_REPLICATE);
  // Grown by the rim the blocky outline may miss (half a step) and the instrument's blended edge.
  const int r = dilation_px + step / 2;
  if (r > 0) filter_near_edges(out.strict, cv::MORPH_DILATE, disc(r));
  // The grown mask on the grid, dilated alike in whole cells (the hole filling's mask).
  const int reach = r / step + 1;
  cv::dilate(grown, out.coarse, disc(reach));
  if (grown.data == keep.data) return out;
  const cv::Mat added = grown & ~keep;
  const cv::Rect box = cv::boundingRect(added);
  if (box.empty()) return out;
  // The grown mask is the strict one plus the added samples, brought to full size and dilated
  // alike (a dilation of a union is the union of the dilations): only around the added samples, so
  // that a frame pays no second full-size mask.
  const cv::Rect cells =
      cv::Rect(box.x - reach, box.y - reach, box.width + 2 * reach, box.height + 2 * reach) & cv::Rect(0, 0, w, h);
  const cv::Rect pixels(cells.x * step, cells.y * step, cells.width * step, cells.height * step);
  cv::resize(added(cells), out.added, pixels.size(), 0, 0, cv::INTER_NEAREST);
  if (r > 0) dilate_in_place(out.added, disc(r));
  out.added_at = pixels;  // within the frame: the grid's cells are
  return out;
}

cv::Mat InstrumentMasks::grown() const {
  if (added.empty()) return strict;
  cv::Mat g = strict.clone();
  cv::Mat region = g(added_at);
  cv::bitwise_or(region, added, region);
  return g;
}

cv::Mat instrument_mask(const cv::Mat& bgr, int max_saturation, double min_area, int dilation_px) {
  return instrument_masks(bgr, max_saturation, min_area, dilation_px, 0).strict;
}

Preprocessor::Preprocessor(PreprocessConfig config) : config_(std::move(config)) {
  validate_config(config_);
  green_blue_ = config_.monochrome == "green_blue";
  specular_kernel_ = disc(config_.specular_dilation_px);
  fov_kernel_ = disc(config_.fov_erosion_px);
}

cv::Mat Preprocessor::full_view(cv::Size size) const {
  std::lock_guard lock(full_view_->mutex);
  if (full_view_->mask.size() != size) full_view_->mask = cv::Mat(size, CV_8UC1, cv::Scalar(255));
  return full_view_->mask;
}

PreprocessedFrame Preprocessor::process(const cv::Mat& image, PreprocessParts parts) const {
  require_frame(image);
  const int channels = image.channels();

  PreprocessedFrame out;
  // 255 where max(B, G, R) (HSV value; a grey image's grey) is above the field of view's dark
  // threshold, the field of view's input: the colour pass writes it with the other planes, a grey
  // image's is computed only when a pixel is at or below the threshold.
  cv::Mat bright;
  // The bounding box of the highlight pixels before the dilation (empty: none), and whether any
  // pixel is at or below the field-of-view threshold: the steps below are skipped on frames
  // without any (each is a few passes over a full-size plane and, for the buffers OpenCV
  // allocates, page faults: a real cost at frame rate on HD frames).
  cv::Rect highlights;
  bool any_dark = false;
  cv::Mat colour;  // the BGR image (empty for a grey one)
  if (channels == 1) {
    out.gray = image.clone();
    // Without colour there is no saturation: brightness alone marks a highlight.
    out.specular_mask = image >= config_.specular_min_value;
    highlights = cv::boundingRect(out.specular_mask);
    double darkest = 0;
    cv::minMaxLoc(image, &darkest);
    any_dark = darkest <= config_.fov_dark_threshold;
    if (any_dark && config_.fov_mask) bright = image > config_.fov_dark_threshold;
  } else {
    cv::Mat& bgr = colour;
    if (channels == 4) {
      cv::cvtColor(image, bgr, cv::COLOR_BGRA2BGR);
    } else {
      bgr = image;
    }
    // One pass instead of a full HSV conversion (which computes a hue nothing here reads and writes
    // a three-channel image); it also finds the darkest value and whether any pixel is specular
    // (no separate passes for those).
    out.gray.create(bgr.size(), CV_8UC1);
    out.specular_mask.create(bgr.size(), CV_8UC1);
    bright.create(bgr.size(), CV_8UC1);
    const int rows = bgr.rows, cols = bgr.cols;
    uchar darkest = 255;
    bool any_specular = false;
    for (int y = 0; y < rows; ++y) {
      darkest =
          std::min(darkest, colour_row(bgr.ptr<uchar>(y), cols, config_.specular_max_saturation,
                                       config_.specular_min_value, config_.fov_dark_threshold, out.gray.ptr<uchar>(y),
                                       out.specular_mask.ptr<uchar>(y), bright.ptr<uchar>(y), any_specular));
    }
    if (any_specular) highlights = cv::boundingRect(out.specular_mask);
    any_dark = darkest <= config_.fov_dark_threshold;
    if (!green_blue_) cv::cvtColor(bgr, out.gray, cv::COLOR_BGR2GRAY);
  }
  // Morphology is skipped where it cannot change anything (no highlight; nothing outside the view):
  // on an HD frame each costs milliseconds of the tracking budget.
  // Only around the highlights: outside their bounding box grown by the kernel's radius a dilated
  // mask stays zero (highlights are small and few: a fraction of the frame's cost). In place.
  auto dilate_highlights = [&](cv::Mat& mask, const cv::Mat& kernel) {
    if (kernel.empty()) return;
    const int r = kernel.cols / 2;
    const cv::Rect& box = highlights;
    const cv::Rect grown =
        cv::Rect(box.x - r, box.y - r, box.width + 2 * r, box.height + 2 * r) & cv::Rect(0, 0, mask.cols, mask.rows);
    cv::Mat region = mask(grown);
    dilate_in_place(region, kernel);
  };
  if (!highlights.empty()) dilate_highlights(out.specular_mask, specular_kernel_);

  if (config_.fov_mask && any_dark) {
    out.fov_mask = fov_from_bright(bright);
    // In place, and a mask that is all in view has no tile to erode (the border never erodes it).
    if (!fov_kernel_.empty()) filter_near_edges(out.fov_mask, cv::MORPH_ERODE, fov_kernel_);
  } else {
    // Nothing at or below the dark threshold (the largest bright region is the frame itself), or
    // the field-of-view mask is off: the whole frame is in view.
    out.fov_mask = full_view(image.size());
  }
  // Instruments are left out like highlights (a grey image has no saturation: its value alone
  // cannot tell metal from tissue). Without growth: that is densification's alone.
  cv::Mat feature_excluded;
  if (!highlights.empty()) feature_excluded = out.specular_mask;
  if (config_.instrument_mask && !colour.empty()) {
    out.instrument_mask = instrument_masks(colour, config_.instrument_max_saturation, config_.instrument_min_area,
                                           config_.instrument_dilation_px, 0)
                              .strict;
    if (!out.instrument_mask.empty()) {
      if (feature_excluded.empty()) {
        feature_excluded = out.instrument_mask;
      } else {
        // Into a new buffer: feature_excluded is the specular mask's, which keeps highlights only.
        cv::Mat features;
        cv::bitwise_or(out.specular_mask, out.instrument_mask, features);
        feature_excluded = features;
      }
    }
  }
  // Shares fov_mask's buffer when nothing is left out (see PreprocessedFrame).
  out.valid_mask = feature_excluded.empty() ? out.fov_mask : view_without(out.fov_mask, feature_excluded);
  if (parts == PreprocessParts::kAll) {
    DensificationMasks dense = densification_masks(colour.empty() ? image : colour, out.fov_mask);
    out.dense_valid_mask = std::move(dense.valid);
    out.instrument_coarse = std::move(dense.instrument_coarse);
  }
  return out;
}

DensificationMasks Preprocessor::densification_masks(const cv::Mat& image, const cv::Mat& view) const {
  require_frame(image);
  if (view.type() != CV_8UC1 || view.size() != image.size())
    throw InputError("Preprocessor: the view mask must be CV_8UC1 " + std::to_string(image.cols) + "x" +
                     std::to_string(image.rows) + ", received " +
                     (view.empty() ? std::string("an empty image") : describe(view)));
  // The highlights before any dilation, and their bounds (empty: none), as process() finds them.
  cv::Mat colour, highlights;
  cv::Rect box;
  if (image.channels() == 1) {
    highlights = image >= config_.specular_min_value;
    box = cv::boundingRect(highlights);
  } else {
    if (image.channels() == 4) {
      cv::cvtColor(image, colour, cv::COLOR_BGRA2BGR);
    } else {
      colour = image;
    }
    highlights.create(colour.size(), CV_8UC1);
    std::vector<uchar> gray(static_cast<std::size_t>(colour.cols)), bright(gray.size());
    bool any = false;
    for (int y = 0; y < colour.rows; ++y)
      colour_row(colour.ptr<uchar>(y), colour.cols, config_.specular_max_saturation, config_.specular_min_value,
                 config_.fov_dark_threshold, gray.data(), highlights.ptr<uchar>(y), bright.data(), any);
    if (any) box = cv::boundingRect(highlights);
  }
  // Left out: the highlights grown by their halo only, and the instruments grown over thin tips.
  cv::Mat excluded;
  if (!box.empty()) excluded = dense_highlight_mask(highlights, box, config_.dense_specular_dilation_px);
  DensificationMasks out;
  if (config_.instrument_mask && !colour.empty()) {
    InstrumentMasks m = instrument_masks(colour, config_.instrument_max_saturation, config_.instrument_min_area,
                                         config_.instrument_dilation_px, config_.instrument_grow_saturation);
    out.instrument_coarse = m.coarse;
    if (!m.strict.empty()) {
      // Both buffers are this call's own: combined in place.
      if (excluded.empty()) {
        excluded = m.strict;
      } else {
        cv::bitwise_or(excluded, m.strict, excluded);
      }
      // The growth, around itself alone.
      if (!m.added.empty()) {
        cv::Mat region = excluded(m.added_at);
        cv::bitwise_or(region, m.added, region);
      }
    }
  }
  out.valid = excluded.empty() ? view : view_without(view, excluded);
  return out;
}

}  // namespace qdslam
