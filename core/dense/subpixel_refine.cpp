// Warped-window sub-pixel refinement (see subpixel_refine.hpp).
#include "core/dense/subpixel_refine.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <string>

#include "core/base/error.hpp"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

namespace qdslam {
namespace {

enum class Outcome : std::uint8_t { kRefined, kFrontoParallel, kDropped, kKept, kMasked };

// Counts of masked (0) pixels of a valid mask over any rectangle (an integral image); empty = none.
class MaskedCount {
 public:
  explicit MaskedCount(const cv::Mat& valid) {
    if (valid.empty() || cv::countNonZero(valid) == valid.rows * valid.cols) return;
    cv::Mat masked = valid == 0;
    cv::integral(masked / 255, sums_, CV_32S);
  }
  // Masked pixels in [x0, x1] x [y0, y1] (clipped to the image).
  int in(int x0, int y0, int x1, int y1) const {
    if (sums_.empty()) return 0;
    x0 = std::max(x0, 0);
    y0 = std::max(y0, 0);
    x1 = std::min(x1 + 1, sums_.cols - 1);
    y1 = std::min(y1 + 1, sums_.rows - 1);
    if (x0 >= x1 || y0 >= y1) return 0;
    return sums_.at<int>(y1, x1) - sums_.at<int>(y0, x1) - sums_.at<int>(y1, x0) + sums_.at<int>(y0, x0);
  }

 private:
  cv::Mat sums_;
};

// Half-distance (px) of the finite differences that give the warp's Jacobian: about half the
// window radius, so the affine map fits the projection over the window rather than at its centre.
constexpr int kJacobianStep = 4;
// Plane fit: every kPlaneStride-th neighbour in each direction, at least kMinPlaneSamples of them.
constexpr int kPlaneStride = 2;
constexpr int kMinPlaneSamples = 12;
static_assert(kPlaneStride == 2, "PlaneGrids splits the depths by the parity of x and y");

// Four floats / int32 in vector lanes (GCC / Clang vector extensions: SSE2 on x86-64, NEON on
// ARM, plain scalar code elsewhere).
using F4 = float __attribute__((vector_size(16)));
using I4 = std::int32_t __attribute__((vector_size(16)));
constexpr F4 kLanes = {0.0f, 1.0f, 2.0f, 3.0f};

// The sampled window: steps sx, sy (px), offsets -ex .. ex, -ey .. ey within radius r.
struct Grid {
  int sx, sy, r;
  int ex() const { return r / sx * sx; }
  int ey() const { return r / sy * sy; }
  int nx() const { return 2 * (r / sx) + 1; }
  int ny() const { return 2 * (r / sy) + 1; }
};

struct Plane {  // inverse depth = c + a * dx + b * dy around the match (dx, dy in pixels)
  double a = 0, b = 0, c = 0;
};

#if defined(__x86_64__) && defined(__GNUC__)
#define QDSLAM_REFINE_AVX2 1
// The warped windows' sums with AVX2 gathers, eight samples at a time over the whole window
// (the portable path goes row by row, four at a time, with scalar corner loads, and those sums
// are most of the refinement's time). Only called after __builtin_cpu_supports("avx2").
// `base`, `stride`: the 8-bit second image, readable for 2 bytes past its last pixel. A bilinear
// cell's two upper corners are one 32-bit gather of four bytes (and the lower two another): half
// the gathers of a float image, and no float copy of the image per pair; the corners' values, and
// so the sums, are those of the float image.
// `offx`, `offy`: the window's sample offsets (px), `f` its zero-mean reference values, `n` of each,
// all padded with zeros to a multiple of 8. For each of `k` centres, sums of g, g^2 and f g.
__attribute__((target("avx2"))) void warped_sums_avx2(const std::uint8_t* base, int stride, const float* offx,
                                                      const float* offy, const float* f, int n,
                                                      const Eigen::Matrix2d& J, const double* cx, const double* cy,
                                                      int k, double* sg, double* sgg, double* sfg) {
  const __m256 j00 = _mm256_set1_ps(static_cast<float>(J(0, 0))), j01 = _mm256_set1_ps(static_cast<float>(J(0, 1)));
  const __m256 j10 = _mm256_set1_ps(static_cast<float>(J(1, 0))), j11 = _mm256_set1_ps(static_cast<float>(J(1, 1)));
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i vstride = _mm256_set1_epi32(stride);
  const __m256i byte = _mm256_set1_epi32(0xff);
  const int* top_row = reinterpret_cast<const int*>(base);
  const int* bottom_row = reinterpret_cast<const int*>(base + stride);
  __m256 vg[3], vgg[3], vfg[3], vcx[3], vcy[3];
  for (int c = 0; c < k; ++c) {
    vg[c] = vgg[c] = vfg[c] = _mm256_setzero_ps();
    vcx[c] = _mm256_set1_ps(static_cast<float>(cx[c]));
    vcy[c] = _mm256_set1_ps(static_cast<float>(cy[c]));
  }
  for (int i = 0; i < n; i += 8) {
    const __m256 live = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(n - i), lanes));
    const __m256 ox = _mm256_loadu_ps(offx + i), oy = _mm256_loadu_ps(offy + i), fv = _mm256_loadu_ps(f + i);
    const __m256 dx = _mm256_add_ps(_mm256_mul_ps(j00, ox), _mm256_mul_ps(j01, oy));
    const __m256 dy = _mm256_add_ps(_mm256_mul_ps(j10, ox), _mm256_mul_ps(j11, oy));
    for (int c = 0; c < k; ++c) {
      const __m256 px = _mm256_add_ps(vcx[c], dx), py = _mm256_add_ps(vcy[c], dy);
      // Truncation is the floor: the caller's bounds check keeps every position >= 0.
      const __m256i ix = _mm256_cvttps_epi32(px), iy = _mm256_cvttps_epi32(py);
      const __m256 fx = _mm256_sub_ps(px, _mm256_cvtepi32_ps(ix)), fy = _mm256_sub_ps(py, _mm256_cvtepi32_ps(iy));
      const __m256i idx = _mm256_add_epi32(_mm256_mullo_epi32(iy, vstride), ix);
      // Bytes p[0..3] of the two rows; corners p[0] and p[1] of each.
      const __m256i t = _mm256_i32gather_epi32(top_row, idx, 1), b = _mm256_i32gather_epi32(bottom_row, idx, 1);
      const __m256 v00 = _mm256_cvtepi32_ps(_mm256_and_si256(t, byte));
      const __m256 v01 = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32(t, 8), byte));
      const __m256 v10 = _mm256_cvtepi32_ps(_mm256_and_si256(b, byte));
      const __m256 v11 = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32(b, 8), byte));
      const __m256 top = _mm256_add_ps(v00, _mm256_mul_ps(fx, _mm256_sub_ps(v01, v00)));
      const __m256 bot = _mm256_add_ps(v10, _mm256_mul_ps(fx, _mm256_sub_ps(v11, v10)));
      const __m256 g = _mm256_and_ps(_mm256_add_ps(top, _mm256_mul_ps(fy, _mm256_sub_ps(bot, top))), live);
      vg[c] = _mm256_add_ps(vg[c], g);
      vgg[c] = _mm256_add_ps(vgg[c], _mm256_mul_ps(g, g));
      vfg[c] = _mm256_add_ps(vfg[c], _mm256_mul_ps(fv, g));
    }
  }
  // Each lane summed at most ceil(51 * 51 / 8) terms in float; the lanes are added in double.
  for (int c = 0; c < k; ++c) {
    alignas(32) float a[8], b[8], d[8];
    _mm256_store_ps(a, vg[c]);
    _mm256_store_ps(b, vgg[c]);
    _mm256_store_ps(d, vfg[c]);
    sg[c] = sgg[c] = sfg[c] = 0.0;
    for (int l = 0; l < 8; ++l) {
      sg[c] += a[l];
      sgg[c] += b[l];
      sfg[c] += d[l];
    }
  }
}
#endif

// Whether the refinement runs the AVX2 kernel: kAuto on a CPU that has it.
bool use_avx2([[maybe_unused]] RefineKernel kernel) {
#ifdef QDSLAM_REFINE_AVX2
  return kernel == RefineKernel::kAuto && __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

// The pair's unrefined depths (and their inverses) split into four grids by the parity of x and y,
// so that the plane fit's samples, every kPlaneStride-th pixel, lie side by side. Columns are
// padded with zeros (no match) on both sides: a window row reaching out of the image, and the
// last vector of a row, read zeros instead of being clipped.
struct PlaneGrids {
  struct Grid {
    int width = 0, height = 0, pad = 0;
    std::size_t stride = 0;
    std::vector<float> depth, inverse;
    const float* depth_at(int i, int j) const { return depth.data() + offset(i, j); }
    const float* inverse_at(int i, int j) const { return inverse.data() + offset(i, j); }
    std::size_t offset(int i, int j) const {
      return static_cast<std::size_t>(j) * stride + static_cast<std::size_t>(i + pad);
    }
  };
  std::array<Grid, 4> grids;
  const Grid& of(int px, int py) const { return grids[static_cast<std::size_t>(2 * py + px)]; }

  // The depths of `matches` in a w x h first image (other pixels: no match). `reach`: the
  // farthest sample offset (px) from a window's centre. `even_only`: every match sits on an even
  // x and y (matches of a coarser pyramid level), so the other three grids, which the fit then
  // never reads, are left empty (their allocation and zeroing were most of a coarse pair's cost).
  PlaneGrids(const std::vector<PixelMatch>& matches, int w, int h, int reach, bool even_only) {
    const int pad = reach / kPlaneStride + 8;  // reach in grid columns, plus a vector and rounding
    for (int py = 0; py < 2; ++py)
      for (int px = 0; px < 2; ++px) {
        Grid& g = grids[static_cast<std::size_t>(2 * py + px)];
        g.width = (w - px + 1) / 2;
        g.height = (h - py + 1) / 2;
        g.pad = pad;
        g.stride = static_cast<std::size_t>(g.width + 2 * pad);
        if (even_only && (px != 0 || py != 0)) {
          g.height = 0;  // no row: the fit's loops over rows do not run
          continue;
        }
        g.depth.assign(g.stride * static_cast<std::size_t>(std::max(g.height, 0)), 0.0f);
        g.inverse.assign(g.depth.size(), 0.0f);
      }
    for (const PixelMatch& m : matches) {
      Grid& g = grids[static_cast<std::size_t>(2 * (m.first.y & 1) + (m.first.x & 1))];
      const std::size_t i = g.offset(m.first.x >> 1, m.first.y >> 1);
      g.depth[i] = m.depth;
      g.inverse[i] = m.depth > 0.0f ? 1.0f / m.depth : 0.0f;
    }
  }
};

// Least-squares plane of inverse depth over the pair's matches around (x, y) (within R px, the
// grids' depths) that lie within kPlaneDepthGate of depth z; `ok` false (and the fronto-parallel plane) without enough
// spread.
Plane fit_plane(const PlaneGrids& grids, int R, int x, int y, double z, bool& ok) {
  // Sums over the samples within the gate, branch-free (a sample outside it has weight 0):
  // count, dx, dy, dx^2, dx dy, dy^2, and inverse depth relative to the match's (r = 1/d - 1/z,
  // small, so that float sums keep its slope) times 1, dx, dy. The samples of one window row
  // are contiguous in the parity grid of the row's first sample (PlaneGrids), four per vector.
  const float zf = static_cast<float>(z), gate = static_cast<float>(kPlaneDepthGate * z), rz = 1.0f / zf;
  const int x0 = x - R, y0 = y - R;
  const PlaneGrids::Grid& g = grids.of(x0 & 1, y0 & 1);
  const int i0 = x0 >> 1, j0 = y0 >> 1;          // arithmetic shifts: floor, also left of the image
  const int per_row = 2 * R / kPlaneStride + 1;  // samples per window row (and rows)
  const int vectors = (per_row + 3) / 4;
  const int j_begin = std::max(j0, 0), j_end = std::min(j0 + per_row, g.height);
  const F4 one = {1.0f, 1.0f, 1.0f, 1.0f};
  F4 sw = {0, 0, 0, 0}, swx = sw, swxx = sw, sr = sw, srx = sw, swy = sw, swxy = sw, swyy = sw, sry = sw;
  for (int j = j_begin; j < j_end; ++j) {
    const float fy = static_cast<float>(kPlaneStride * (j - j0) - R);
    const float* drow = g.depth_at(i0, j);
    const float* irow = g.inverse_at(i0, j);
    F4 rw = {0, 0, 0, 0}, rwx = rw, rwxx = rw, rr = rw, rrx = rw;
    for (int v = 0; v < vectors; ++v) {
      F4 d, inv;
      std::memcpy(&d, drow + 4 * v, sizeof(F4));
      std::memcpy(&inv, irow + 4 * v, sizeof(F4));
      const F4 fx = kLanes * static_cast<float>(kPlaneStride) + static_cast<float>(kPlaneStride * 4 * v - R);
      const F4 diff = d - zf;
      const I4 lane = {0, 1, 2, 3};
      const I4 in = (d > 0.0f) & (diff <= gate) & (diff >= -gate) & ((lane + 4 * v) < per_row);
      const F4 w = std::bit_cast<F4>(std::bit_cast<I4>(one) & in);
      const F4 r = std::bit_cast<F4>(std::bit_cast<I4>(inv - rz) & in);
      rw += w;
      rwx += w * fx;
      rwxx += w * fx * fx;
      rr += r;
      rrx += r * fx;
    }
    sw += rw;
    swx += rwx;
    swxx += rwxx;
    sr += rr;
    srx += rrx;
    swy += rw * fy;
    swxy += rwx * fy;
    swyy += rw * (fy * fy);
    sry += rr * fy;
  }
  auto total = [](F4 v) { return (v[0] + v[1]) + (v[2] + v[3]); };
  const float m1 = total(sw), mx = total(swx), my = total(swy), mxx = total(swxx), mxy = total(swxy), myy = total(swyy),
              t0 = total(sr), tx = total(srx), ty = total(sry);
  const int count = static_cast<int>(m1);
  Plane p{0.0, 0.0, 1.0 / z};
  ok = false;
  if (count < kMinPlaneSamples) return p;
  Eigen::Matrix3d A;
  A << m1, mx, my, mx, mxx, mxy, my, mxy, myy;
  const Eigen::Vector3d bvec(t0, tx, ty);
  // Spread: the offsets' covariance must not be degenerate (a line of samples).
  const double sxx = A(1, 1) / count - (A(0, 1) / count) * (A(0, 1) / count);
  const double syy = A(2, 2) / count - (A(0, 2) / count) * (A(0, 2) / count);
  const double sxy = A(1, 2) / count - (A(0, 1) / count) * (A(0, 2) / count);
  if (sxx * syy - sxy * sxy < 0.1 * R * R * 0.1 * R * R) return p;
  const Eigen::Vector3d sol = A.ldlt().solve(bvec);
  if (!sol.allFinite()) return p;
  // The plane through the match itself: keep its slope, anchor it at the match's depth.
  p.a = sol(1);
  p.b = sol(2);
  ok = true;
  return p;
}

class Refiner {
 public:
  // `grids`: the unrefined depth of every first pixel (0 = no match), by parity.
  // `fit_radius`: plane_fit_radius(). The second image `second` as the kernel reads it: with
  // `avx2` (use_avx2()) `second8`, 8-bit with a spare row below it; else `second_f`, in float.
  Refiner(const PairContext& ctx, const cv::Mat& first, cv::Size second, const cv::Mat& second8,
          const cv::Mat& second_f, const PlaneGrids& grids, int fit_radius, bool avx2)
      : ctx_(ctx),
        first_(first),
        second_size_(second),
        second8_(second8),
        second_f_(second_f),
        grids_(grids),
        masked_first_(ctx.valid_first),
        masked_second_(ctx.valid_second),
        w_(first.cols),
        h_(first.rows),
        r_(ctx.config.refine_window / 2),
        s_(ctx.config.refine_stride),
        fit_radius_(fit_radius),
        along_x_(Grid{1, s_, r_}),
        along_y_(Grid{s_, 1, r_}),
        avx2_(avx2) {}

  // `ref_`: scratch of the caller's thread.
  Outcome refine(PixelMatch& m, std::vector<float>& ref_) const {
    const int x = m.first.x, y = m.first.y;
    if (x - r_ < 0 || y - r_ < 0 || x + r_ >= w_ || y + r_ >= h_) return Outcome::kKept;
    if (masked_first_.in(x - r_, y - r_, x + r_, y + r_) > 0) return Outcome::kMasked;
    bool fitted = true;
    const Plane plane = fit_plane(grids_, fit_radius_, x, y, m.depth, fitted);
    Eigen::Matrix2d J;
    if (!jacobian(x, y, plane, J)) {
      const Plane flat{0.0, 0.0, 1.0 / m.depth};
      if (!jacobian(x, y, flat, J)) return Outcome::kKept;
      fitted = false;
    }
    const auto line = ctx_.geometry.local_line(x, y, m.depth);
    if (!line) return Outcome::kKept;
    {
      // The warped window's bounding box around the match, with room for the parabola's steps.
      const double ex = r_ * (std::abs(J(0, 0)) + std::abs(J(0, 1))) + kMaxRefineShiftPx + 2.0 * kRefineStepPx;
      const double ey = r_ * (std::abs(J(1, 0)) + std::abs(J(1, 1))) + kMaxRefineShiftPx + 2.0 * kRefineStepPx;
      const Eigen::Vector2d& c = m.second_px;
      if (masked_second_.in(static_cast<int>(std::floor(c.x() - ex)), static_cast<int>(std::floor(c.y() - ey)),
                            static_cast<int>(std::ceil(c.x() + ex)), static_cast<int>(std::ceil(c.y() + ey))) > 0)
        return Outcome::kMasked;
    }
    const Eigen::Vector2d dir = line->direction;

    // Reference window, zero mean. Every pixel along the line's dominant axis (where the shift is
    // measured), every s_-th across it, symmetric about the centre.
    const bool horizontal = std::abs(dir.x()) >= std::abs(dir.y());
    const Grid grid{horizontal ? 1 : s_, horizontal ? s_ : 1, r_};
    const int n = grid.nx() * grid.ny();
    // Zero-padded to a multiple of 8 for the vector kernel (which masks the padding's samples).
    ref_.assign(static_cast<std::size_t>((n + 7) / 8 * 8), 0.0f);
    double mean = 0.0;
    for (int dy = -grid.ey(), k = 0; dy <= grid.ey(); dy += grid.sy) {
      const std::uint8_t* row = first_.ptr<std::uint8_t>(y + dy);
      for (int dx = -grid.ex(); dx <= grid.ex(); dx += grid.sx, ++k) {
        ref_[static_cast<std::size_t>(k)] = row[x + dx];
        mean += row[x + dx];
      }
    }
    mean /= n;
    double ref_ss = 0.0;
    for (int k = 0; k < n; ++k) {
      float& v = ref_[static_cast<std::size_t>(k)];
      v = static_cast<float>(v - mean);
      ref_ss += static_cast<double>(v) * v;
    }
    if (!(ref_ss > 0.0)) return Outcome::kKept;

    const Eigen::Vector2d p0 = m.second_px;
    auto ncc = [&](double t, double& out) {
      const Eigen::Vector2d c[1] = {p0 + t * dir};
      double v[1];
      if (!score(c, J, grid, ref_, ref_ss, v)) return false;
      out = v[0];
      return true;
    };
    const double h = kRefineStepPx;
    double t0 = 0.0, c0 = 0.0, cm = 0.0, cp = 0.0;
    {
      const Eigen::Vector2d c[3] = {p0 - h * dir, p0, p0 + h * dir};
      double v[3];
      if (!score(c, J, grid, ref_, ref_ss, v)) return Outcome::kKept;
      cm = v[0];
      c0 = v[1];
      cp = v[2];
    }
    // Move towards the higher side while the centre is not the best (at most to the shift bound).
    for (int step = 0; step < 2 && (cm > c0 || cp > c0); ++step) {
      if (cp > cm) {
        t0 += h;
        cm = c0;
        c0 = cp;
        if (!ncc(t0 + h, cp)) return Outcome::kKept;
      } else {
        t0 -= h;
        cp = c0;
        c0 = cm;
        if (!ncc(t0 - h, cm)) return Outcome::kKept;
      }
    }
    const double curv = cm - 2.0 * c0 + cp;
    if (!(curv < 0.0) || cm > c0 || cp > c0) return Outcome::kDropped;
    const double t = t0 + 0.5 * h * (cm - cp) / curv;
    if (std::abs(t) > kMaxRefineShiftPx) return Outcome::kDropped;
    const Eigen::Vector2d px = p0 + t * dir;
    const auto tri = ctx_.geometry.triangulate(x, y, px);
    // The refined position lies on the epipolar line: its distance from it is not checked.
    const TriangulationCheck check = check_triangulated(tri, ctx_.depth_range, ctx_.config);
    if (check != TriangulationCheck::kPass && check != TriangulationCheck::kReprojection) return Outcome::kDropped;
    m.second_px = px;
    m.depth = static_cast<float>(tri->depth);
    m.sigma = static_cast<float>(kMatchSigmaPx * tri->depth_per_px);
    return fitted ? Outcome::kRefined : Outcome::kFrontoParallel;
  }

 private:
  // Affine map of first-window offsets to the second image induced by `plane` at (x, y).
  bool jacobian(int x, int y, const Plane& plane, Eigen::Matrix2d& J) const {
    const int s = std::min({kJacobianStep, x, y, w_ - 1 - x, h_ - 1 - y});
    if (s < 1) return false;
    auto project = [&](int dx, int dy, Eigen::Vector2d& out) {
      const double rho = plane.c + plane.a * dx + plane.b * dy;
      if (!(rho > 0.0)) return false;
      const auto p = ctx_.geometry.project_second(ctx_.geometry.point_first(x + dx, y + dy, 1.0 / rho));
      if (!p) return false;
      out = *p;
      return true;
    };
    Eigen::Vector2d xp, xm, yp, ym;
    if (!project(s, 0, xp) || !project(-s, 0, xm) || !project(0, s, yp) || !project(0, -s, ym)) return false;
    J.col(0) = (xp - xm) / (2.0 * s);
    J.col(1) = (yp - ym) / (2.0 * s);
    // A warp that shrinks or stretches the window by more than 2x is a bad plane, not a view.
    const double det = J.determinant();
    return std::isfinite(det) && det > 0.25 && det < 4.0;
  }

  // ZNCC of the reference window against the second image sampled at centres[k] + J * offset,
  // for K centres in one pass over the window (they share the reference values and the loop).
  template <int K>
  bool score(const Eigen::Vector2d (&centres)[K], const Eigen::Matrix2d& J, const Grid& grid,
             const std::vector<float>& ref, double ref_ss, double (&out)[K]) const {
    // The warped window is a parallelogram: its corners bound it.
    const double ex = r_ * (std::abs(J(0, 0)) + std::abs(J(0, 1))), ey = r_ * (std::abs(J(1, 0)) + std::abs(J(1, 1)));
    for (const Eigen::Vector2d& c : centres)
      if (!(c.x() - ex >= 0.0 && c.y() - ey >= 0.0 && c.x() + ex < w2() - 1 && c.y() + ey < h2() - 1)) return false;
    double sg[K] = {}, sgg[K] = {}, sfg[K] = {};
#ifdef QDSLAM_REFINE_AVX2
    if (avx2_) {
      const WindowOffsets& o = grid.sx == 1 ? along_x_ : along_y_;
      double cx[K], cy[K];
      for (int k = 0; k < K; ++k) {
        cx[k] = centres[k].x();
        cy[k] = centres[k].y();
      }
      warped_sums_avx2(second8_.ptr<std::uint8_t>(0), static_cast<int>(second8_.step1()), o.x.data(), o.y.data(),
                       ref.data(), o.n, J, cx, cy, K, sg, sgg, sfg);
      return ncc_of(sg, sgg, sfg, o.n, ref_ss, out);
    }
#endif
    const int side = grid.nx(), e = grid.ex();
    const float jxx = static_cast<float>(J(0, 0) * grid.sx), jyx = static_cast<float>(J(1, 0) * grid.sx);
    const std::size_t stride = second_f_.step1();
    const float* base = second_f_.ptr<float>(0);
    const float* f = ref.data();
    for (int dy = -grid.ey(); dy <= grid.ey(); dy += grid.sy, f += side) {
      for (int k = 0; k < K; ++k) {
        const float rx = static_cast<float>(centres[k].x() + J(0, 1) * dy - J(0, 0) * e);
        const float ry = static_cast<float>(centres[k].y() + J(1, 1) * dy - J(1, 0) * e);
        // Row sums in float (at most 51 terms of <= 255^2), the window sums in double. Four
        // samples at a time in vector lanes (the corner loads are scalar: the warped positions
        // are arbitrary), the rest one by one.
        F4 vg = {0, 0, 0, 0}, vgg = vg, vfg = vg;
        int i = 0;
        for (; i + 4 <= side; i += 4) {
          const F4 fi = kLanes + static_cast<float>(i);
          const F4 px = rx + jxx * fi, py = ry + jyx * fi;
          // Truncation is the floor here: the bounds check above keeps every position >= 0.
          const I4 ix = __builtin_convertvector(px, I4), iy = __builtin_convertvector(py, I4);
          const F4 fx = px - __builtin_convertvector(ix, F4), fy = py - __builtin_convertvector(iy, F4);
          alignas(16) float c00[4], c01[4], c10[4], c11[4];
          for (int l = 0; l < 4; ++l) {
            const float* p = base + static_cast<std::size_t>(iy[l]) * stride + static_cast<std::size_t>(ix[l]);
            c00[l] = p[0];
            c01[l] = p[1];
            c10[l] = p[stride];
            c11[l] = p[stride + 1];
          }
          F4 v00, v01, v10, v11, fv;
          std::memcpy(&v00, c00, sizeof(F4));
          std::memcpy(&v01, c01, sizeof(F4));
          std::memcpy(&v10, c10, sizeof(F4));
          std::memcpy(&v11, c11, sizeof(F4));
          std::memcpy(&fv, f + i, sizeof(F4));
          const F4 top = v00 + fx * (v01 - v00);
          const F4 bot = v10 + fx * (v11 - v10);
          const F4 g = top + fy * (bot - top);
          vg += g;
          vgg += g * g;
          vfg += fv * g;
        }
        float rg = (vg[0] + vg[1]) + (vg[2] + vg[3]);
        float rgg = (vgg[0] + vgg[1]) + (vgg[2] + vgg[3]);
        float rfg = (vfg[0] + vfg[1]) + (vfg[2] + vfg[3]);
        for (; i < side; ++i) {
          const float px = rx + jxx * static_cast<float>(i), py = ry + jyx * static_cast<float>(i);
          const int ix = static_cast<int>(px), iy = static_cast<int>(py);
          const float fx = px - static_cast<float>(ix), fy = py - static_cast<float>(iy);
          const float* p = base + static_cast<std::size_t>(iy) * stride + static_cast<std::size_t>(ix);
          const float top = p[0] + fx * (p[1] - p[0]);
          const float bot = p[stride] + fx * (p[stride + 1] - p[stride]);
          const float g = top + fy * (bot - top);
          rg += g;
          rgg += g * g;
          rfg += f[i] * g;
        }
        sg[k] += rg;
        sgg[k] += rgg;
        sfg[k] += rfg;
      }
    }
    return ncc_of(sg, sgg, sfg, grid.nx() * grid.ny(), ref_ss, out);
  }

  // ZNCC from the window sums of n samples (false for a flat window).
  template <int K>
  static bool ncc_of(const double (&sg)[K], const double (&sgg)[K], const double (&sfg)[K], int n, double ref_ss,
                     double (&out)[K]) {
    for (int k = 0; k < K; ++k) {
      const double var = sgg[k] - sg[k] * sg[k] / n;
      if (!(var > 0.0)) return false;
      out[k] = sfg[k] / std::sqrt(ref_ss * var);
    }
    return true;
  }

  int w2() const { return second_size_.width; }
  int h2() const { return second_size_.height; }

  const PairContext& ctx_;
  const cv::Mat& first_;
  const cv::Size second_size_;
  const cv::Mat& second8_;
  const cv::Mat& second_f_;
  const PlaneGrids& grids_;
  const MaskedCount masked_first_, masked_second_;
  int w_, h_, r_;
  int s_;           // sampling step of the window across the epipolar line (px)
  int fit_radius_;  // the plane fit's window half side (px)
  // The window's sample offsets in the reference window's order, for the vector kernel: lines
  // along x (every column, every s_-th row) and along y.
  struct WindowOffsets {
    explicit WindowOffsets(const Grid& g) : n(g.nx() * g.ny()) {
      const std::size_t padded = static_cast<std::size_t>((n + 7) / 8 * 8);
      x.assign(padded, 0.0f);
      y.assign(padded, 0.0f);
      std::size_t k = 0;
      for (int dy = -g.ey(); dy <= g.ey(); dy += g.sy)
        for (int dx = -g.ex(); dx <= g.ex(); dx += g.sx, ++k) {
          x[k] = static_cast<float>(dx);
          y[k] = static_cast<float>(dy);
        }
    }
    int n;
    std::vector<float> x, y;
  };
  WindowOffsets along_x_, along_y_;
  bool avx2_ = false;
};

// The plane fit's window half side: the larger of the two windows' half sides, and on a grid of
// matches every `sample_step` pixels a multiple of the step, so that the fit's samples (every
// kPlaneStride-th pixel from the window's corner) fall on the grid's pixels.
int plane_fit_radius(const DensifyConfig& config, int sample_step) {
  const int r = std::max(config.refine_window / 2, config.window / 2);
  if (sample_step <= 1) return r;
  return (r + sample_step - 1) / sample_step * sample_step;
}

}  // namespace

void refine_matches(const PairContext& ctx, const cv::Mat& first, const cv::Mat& second,
                    std::vector<PixelMatch>& matches, RefineCounts& counts, std::size_t* leading, RefineKernel kernel,
                    int sample_step) {
  if (matches.empty()) return;
  if (sample_step < 1 || (sample_step > 1 && sample_step % kPlaneStride != 0))
    throw InputError("refine_matches: sample step " + std::to_string(sample_step) + " must be 1 or a multiple of " +
                     std::to_string(kPlaneStride));
  if (first.type() != CV_8UC1 || second.type() != CV_8UC1)
    throw InputError("refine_matches: the images must be 8-bit single-channel (OpenCV types " +
                     std::to_string(first.type()) + " and " + std::to_string(second.type()) + ")");
  const bool avx2 = use_avx2(kernel);
  cv::Mat second8, second_f;
  if (avx2) {
    // A spare row: the kernel's four-byte gathers read up to 2 bytes past the last pixel.
    second8.create(second.rows + 1, second.cols, CV_8UC1);
    second.copyTo(second8.rowRange(0, second.rows));
    second8.row(second.rows).setTo(0);
  } else {
    second.convertTo(second_f, CV_32F);
  }
  std::vector<Outcome> outcome(matches.size(), Outcome::kKept);
  // Every match reads only the unrefined depths, so the result does not depend on the order or
  // the threads.
  const int fit_radius = plane_fit_radius(ctx.config, sample_step);
  const PlaneGrids grids(matches, first.cols, first.rows, fit_radius, sample_step > 1);
  const Refiner refiner(ctx, first, second.size(), second8, second_f, grids, fit_radius, avx2);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, matches.size(), 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<float> scratch;
    for (std::size_t i = r.begin(); i != r.end(); ++i) outcome[i] = refiner.refine(matches[i], scratch);
  });
  std::size_t out = 0, lead = 0;
  const std::size_t lead_in = leading ? std::min(*leading, matches.size()) : 0;
  for (std::size_t i = 0; i < matches.size(); ++i) {
    switch (outcome[i]) {
      case Outcome::kRefined: ++counts.refined; break;
      case Outcome::kFrontoParallel: ++counts.fronto_parallel; break;
      case Outcome::kDropped: ++counts.dropped; continue;
      case Outcome::kKept: ++counts.kept; break;
      case Outcome::kMasked:
        ++counts.kept;
        ++counts.masked;
        break;
    }
    if (i < lead_in) ++lead;
    matches[out++] = matches[i];
  }
  matches.resize(out);
  if (leading) *leading = lead;
}

}  // namespace qdslam
