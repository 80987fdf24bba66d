// Builds the tissue texture maps. Low-frequency fields (organ colours, masks, vessel noise
// fields with scales of millimetres and more) are evaluated on coarse grids and interpolated;
// only the sub-millimetre noise (capillaries, grain, micro-relief) is evaluated per texel,
// which keeps the build well under a second on one core.
#include "tools/synth/texture.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "core/base/error.hpp"
#include "tools/synth/noise.hpp"

namespace qdslam::synth {
namespace {

float smoothstep(float e0, float e1, float x) {
  float t = (x - e0) / (e1 - e0);
  t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
  return t * t * (3.0f - 2.0f * t);
}

// Vessel cross-section: 1 on the centre line, 0 beyond half-width w.
float vessel_profile(float d, float w) { return 1.0f - smoothstep(0.5f * w, w, d); }

void mix_into(float* c, const float* target, float a) {
  for (int k = 0; k < 3; ++k) c[k] += (target[k] - c[k]) * a;
}

// A regular grid of C interleaved float channels, sampled bilinearly (clamped at the edges).
template <int C>
struct Grid {
  int nx = 0, ny = 0;
  float x0 = 0, y0 = 0, inv_step = 1;
  double step = 1;
  std::vector<float> data;

  Grid(double gx0, double gy0, double gx1, double gy1, double gstep)
      : x0(static_cast<float>(gx0)), y0(static_cast<float>(gy0)), inv_step(static_cast<float>(1.0 / gstep)), step(gstep) {
    nx = static_cast<int>(std::ceil((gx1 - gx0) / gstep)) + 1;
    ny = static_cast<int>(std::ceil((gy1 - gy0) / gstep)) + 1;
    data.resize(static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny) * C);
  }
  double x(int i) const { return x0 + i * step; }
  double y(int j) const { return y0 + j * step; }
  float* at(int i, int j) { return &data[(static_cast<std::size_t>(j) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(i)) * C]; }
  void sample(double px, double py, float* out) const {
    const float u = std::clamp((static_cast<float>(px) - x0) * inv_step, 0.0f, static_cast<float>(nx - 1));
    const float v = std::clamp((static_cast<float>(py) - y0) * inv_step, 0.0f, static_cast<float>(ny - 1));
    const int i = std::min(static_cast<int>(u), nx - 2), j = std::min(static_cast<int>(v), ny - 2);
    const float fu = u - static_cast<float>(i), fv = v - static_cast<float>(j);
    const float* a = &data[(static_cast<std::size_t>(j) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(i)) * C];
    const float* b = a + C;
    const float* d = a + static_cast<std::size_t>(nx) * C;
    const float* e = d + C;
    for (int k = 0; k < C; ++k) {
      const float top = a[k] + (b[k] - a[k]) * fu;
      const float bot = d[k] + (e[k] - d[k]) * fu;
      out[k] = top + (bot - top) * fv;
    }
  }
};

// Stores |grad| (per mm, central differences in x and y) of channel `value` into `slope`.
template <int C>
void store_slope(Grid<C>& g, int value, int slope) {
  const float inv2h = static_cast<float>(0.5 / g.step);
  tbb::parallel_for(0, g.ny, [&](int j) {
    const int jm = std::max(j - 1, 0), jp = std::min(j + 1, g.ny - 1);
    for (int i = 0; i < g.nx; ++i) {
      const int im = std::max(i - 1, 0), ip = std::min(i + 1, g.nx - 1);
      const float gx = (g.at(ip, j)[value] - g.at(im, j)[value]) * inv2h;
      const float gy = (g.at(i, jp)[value] - g.at(i, jm)[value]) * inv2h;
      g.at(i, j)[slope] = std::sqrt(gx * gx + gy * gy);
    }
  });
}

// Bilinear sampling of a Grid along one row of texels: the blend in y is done once per row.
template <int C>
class RowSampler {
 public:
  RowSampler(const Grid<C>& g, double py) : g_(g), row_(static_cast<std::size_t>(g.nx) * C) {
    const float v = std::clamp((static_cast<float>(py) - g.y0) * g.inv_step, 0.0f, static_cast<float>(g.ny - 1));
    const int j = std::min(static_cast<int>(v), g.ny - 2);
    const float fv = v - static_cast<float>(j);
    const float* a = &g.data[static_cast<std::size_t>(j) * static_cast<std::size_t>(g.nx) * C];
    const float* b = a + static_cast<std::size_t>(g.nx) * C;
    for (std::size_t k = 0; k < row_.size(); ++k) row_[k] = a[k] + (b[k] - a[k]) * fv;
  }
  void sample(double px, float* out) const {
    const float u = std::clamp((static_cast<float>(px) - g_.x0) * g_.inv_step, 0.0f, static_cast<float>(g_.nx - 1));
    const int i = std::min(static_cast<int>(u), g_.nx - 2);
    const float fu = u - static_cast<float>(i);
    const float* a = &row_[static_cast<std::size_t>(i) * C];
    for (int k = 0; k < C; ++k) out[k] = a[k] + (a[k + C] - a[k]) * fu;
  }

 private:
  const Grid<C>& g_;
  std::vector<float> row_;
};

// Linear albedo of each tissue kind (laparoscopic tissue under a white xenon/LED light).
constexpr float kTissueRgb[kTissueCount][3] = {
    {0.58f, 0.12f, 0.080f},  // peritoneum: salmon pink
    {0.30f, 0.042f, 0.026f}, // liver: dark red-brown
    {0.30f, 0.25f, 0.13f},   // gallbladder: olive
    {0.64f, 0.17f, 0.12f},   // stomach: pale pink
    {0.56f, 0.095f, 0.066f}, // bowel: red-pink
};
// How much fat each tissue kind carries (omentum and mesentery yes, liver hardly).
constexpr float kTissueFat[kTissueCount] = {0.35f, 0.0f, 0.15f, 0.6f, 1.0f};
constexpr float kFatRgb[3] = {0.74f, 0.50f, 0.19f};
constexpr float kVeinRgb[3] = {0.20f, 0.020f, 0.045f};
constexpr float kArteryRgb[3] = {0.32f, 0.014f, 0.018f};
constexpr float kSmallVesselRgb[3] = {0.38f, 0.025f, 0.03f};
constexpr float kCapillaryRgb[3] = {0.46f, 0.04f, 0.035f};

// Channels of the 1 mm grid: geometry, organ colours and every field varying over centimetres.
enum : int {
  kZ, kBaseR, kBaseG, kBaseB, kFatAffinity, kTone, kHue, kSmooth, kFat, kV1, kV2, kVMask, kWet, kWarpX, kWarpY,
  kSlope1, kSlope2, kCoarseChannels
};
// Channels of the 0.25 mm grid: millimetre and sub-millimetre noise.
enum : int { kV3, kGrain1, kGrain2, kV4, kSlope3, kSlope4, kFineChannels };

constexpr double kSmoothTarget = 0.28;  // fraction of the floor that is low-texture

}  // namespace

std::uint8_t linear_to_srgb8(float v) {
  v = std::clamp(v, 0.0f, 1.0f);
  const float s = v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
  return static_cast<std::uint8_t>(std::lround(s * 255.0f));
}

TissueTexture::TissueTexture(const Scene& scene, std::uint64_t seed, double texel_mm) : texel_(texel_mm) {
  if (!(texel_mm >= 0.02 && texel_mm <= 2.0)) {
    throw ConfigError("texture texel size " + std::to_string(texel_mm) + " mm is out of the allowed range [0.02, 2]");
  }
  build(scene, seed);
  build_mips();
}

void TissueTexture::build(const Scene& scene, std::uint64_t seed) {
  const double xa = scene.x_min(), ya = scene.y_min(), xb = scene.x_max(), yb = scene.y_max();
  x0_ = static_cast<float>(xa);
  y0_ = static_cast<float>(ya);

  const GradientNoise3 n_tone(hash_combine(seed, 11)), n_hue(hash_combine(seed, 12)),
      n_smooth(hash_combine(seed, 13)), n_fat(hash_combine(seed, 14)), n_v1(hash_combine(seed, 15)),
      n_v2(hash_combine(seed, 16)), n_v3(hash_combine(seed, 17)), n_vmask(hash_combine(seed, 18)),
      n_wet(hash_combine(seed, 19)), n_warp(hash_combine(seed, 20)), n_cap(hash_combine(seed, 21)),
      n_grain(hash_combine(seed, 22));

  // Height, organ colours and the fields with scales of centimetres, on a 1 mm grid. The
  // noise is 3-D, evaluated at the surface point, so steep walls are not stretched.
  Grid<kCoarseChannels> coarse(xa, ya, xb, yb, 1.0);
  tbb::parallel_for(0, coarse.ny, [&](int j) {
    for (int i = 0; i < coarse.nx; ++i) {
      const double x = coarse.x(i), y = coarse.y(j);
      float* c = coarse.at(i, j);
      c[kZ] = static_cast<float>(scene.height(x, y));
      const auto w = scene.tissue_weights(x, y);
      for (int k = 0; k < 3; ++k) {
        float v = 0.0f;
        for (int t = 0; t < kTissueCount; ++t) v += w[static_cast<std::size_t>(t)] * kTissueRgb[t][k];
        c[kBaseR + k] = v;
      }
      float fa = 0.0f;
      for (int t = 0; t < kTissueCount; ++t) fa += w[static_cast<std::size_t>(t)] * kTissueFat[t];
      c[kFatAffinity] = fa;
      const float px = static_cast<float>(x), py = static_cast<float>(y), pz = c[kZ];
      c[kTone] = n_tone.fbm(px / 14.0f, py / 14.0f, pz / 14.0f, 3);
      c[kHue] = n_hue.fbm(px / 22.0f, py / 22.0f, pz / 22.0f, 2);
      c[kSmooth] = n_smooth.fbm(px / 38.0f, py / 38.0f, pz / 38.0f, 2, 0.35f);
      c[kFat] = n_fat.fbm(px / 20.0f, py / 20.0f, pz / 20.0f, 2, 0.4f);
      const float wx = 7.0f * n_warp.fbm(px / 21.0f, py / 21.0f, pz / 21.0f, 2);
      const float wy = 7.0f * n_warp.fbm(py / 21.0f + 31.7f, pz / 21.0f, px / 21.0f, 2);
      c[kWarpX] = wx;
      c[kWarpY] = wy;
      const float qx = px + wx, qy = py + wy;
      c[kV1] = n_v1(qx / 32.0f, qy / 32.0f, pz / 32.0f);
      c[kV2] = n_v2(qx / 11.0f, qy / 11.0f, pz / 11.0f);
      c[kVMask] = n_vmask.fbm(px / 26.0f, py / 26.0f, pz / 26.0f, 2);
      c[kWet] = n_wet.fbm(px / 9.0f, py / 9.0f, pz / 9.0f, 2);
    }
  });

  store_slope(coarse, kV1, kSlope1);
  store_slope(coarse, kV2, kSlope2);

  // Millimetre-scale noise (small vessels, grain, capillaries) on a 0.25 mm grid: dense
  // enough for their scales and far cheaper than evaluating them per texel.
  Grid<kFineChannels> fine(xa, ya, xb, yb, 0.25);
  tbb::parallel_for(0, fine.ny, [&](int j) {
    for (int i = 0; i < fine.nx; ++i) {
      const double x = fine.x(i), y = fine.y(j);
      float c[kCoarseChannels];
      coarse.sample(x, y, c);
      const float px = static_cast<float>(x), py = static_cast<float>(y), pz = c[kZ];
      float* f = fine.at(i, j);
      f[kV3] = n_v3((px + c[kWarpX]) / 4.5f, (py + c[kWarpY]) / 4.5f, pz / 4.5f);
      f[kGrain1] = n_grain(px / 0.6f, py / 0.6f, pz / 0.6f);
      f[kGrain2] = n_grain(py / 1.3f + 17.3f, pz / 1.3f, px / 1.3f);
      f[kV4] = n_cap((px + 0.3f * c[kWarpX]) / 1.7f, (py + 0.3f * c[kWarpY]) / 1.7f, pz / 1.7f);
    }
  });
  store_slope(fine, kV3, kSlope3);
  store_slope(fine, kV4, kSlope4);

  // The low-texture threshold is a quantile, so every seed gets the same share of it.
  std::vector<float> sm;
  sm.reserve(coarse.data.size() / kCoarseChannels);
  for (std::size_t k = 0; k < coarse.data.size(); k += kCoarseChannels) sm.push_back(coarse.data[k + kSmooth]);
  const auto q = sm.begin() + static_cast<std::ptrdiff_t>(kSmoothTarget * static_cast<double>(sm.size()));
  std::nth_element(sm.begin(), q, sm.end());
  const float smooth_threshold = *q;

  Level L0;
  L0.nx = static_cast<int>(std::floor((xb - xa) / texel_)) + 1;
  L0.ny = static_cast<int>(std::floor((yb - ya) / texel_)) + 1;
  L0.inv_texel = static_cast<float>(1.0 / texel_);
  const std::size_t nt = static_cast<std::size_t>(L0.nx) * static_cast<std::size_t>(L0.ny);
  L0.texels.resize(nt);
  std::vector<float> bump(nt);
  std::vector<int> smooth_rows(static_cast<std::size_t>(L0.ny), 0);

  tbb::parallel_for(0, L0.ny, [&](int j) {
    int smooth_count = 0;
    const double y = ya + j * texel_;
    const RowSampler<kCoarseChannels> coarse_row(coarse, y);
    const RowSampler<kFineChannels> fine_row(fine, y);
    for (int i = 0; i < L0.nx; ++i) {
      const double x = xa + i * texel_;
      float c[kCoarseChannels], fn[kFineChannels];
      coarse_row.sample(x, c);
      fine_row.sample(x, fn);

      const float smooth = smoothstep(smooth_threshold + 0.035f, smooth_threshold - 0.035f, c[kSmooth]);
      const float rough = 1.0f - smooth;
      const float g1 = fn[kGrain1], g2 = fn[kGrain2], v4 = fn[kV4];
      // Fat: lobulated yellow patches with crisp, irregular borders, mostly on bowel and omentum.
      const float fat = smoothstep(0.18f, 0.30f, c[kFat] + 0.10f * g2 - 0.45f * (1.0f - c[kFatAffinity])) * rough;

      // Distance (mm) to each network's centre line: |noise| / |slope|, the slope floored so
      // that flat stretches of the field do not read as blobs.
      const float d1 = std::abs(c[kV1]) / std::max(c[kSlope1], 0.5f / 32.0f);
      const float d2 = std::abs(c[kV2]) / std::max(c[kSlope2], 0.5f / 11.0f);
      const float d3 = std::abs(fn[kV3]) / std::max(fn[kSlope3], 0.5f / 4.5f);
      const float d4 = std::abs(v4) / std::max(fn[kSlope4], 0.5f / 1.7f);
      const float density = smoothstep(-0.35f, 0.25f, c[kVMask]);
      const float taper = 0.55f + 0.6f * density;  // vessels thin out where the network fades
      const float keep = rough * (1.0f - 0.65f * fat);
      const float a1 = vessel_profile(d1, 0.40f * taper) * smoothstep(-0.5f, -0.2f, c[kVMask]) * keep;
      const float halo = vessel_profile(d1, 1.6f * taper) * smoothstep(-0.5f, -0.2f, c[kVMask]) * keep;
      const float a2 = vessel_profile(d2, 0.20f * taper) * density * keep;
      // Small vessels sprout near the bigger ones, which reads as branching.
      const float near_big = std::max(smoothstep(7.0f, 1.0f, d1), smoothstep(3.5f, 0.5f, d2));
      const float a3 = vessel_profile(d3, 0.11f * taper) * near_big * density * keep;
      const float a4 = vessel_profile(d4, 0.055f) * smoothstep(0.0f, 0.5f, c[kVMask]) * keep;

      float rgb[3] = {c[kBaseR], c[kBaseG], c[kBaseB]};
      const float var = 0.04f + 0.96f * rough;  // even low-texture tissue is not a perfect flat colour
      const float tone = 1.0f + (0.20f * c[kTone] + 0.06f * g2 + 0.045f * g1) * var;
      const float hue = 1.0f + 0.28f * c[kHue] * var;
      rgb[0] *= tone;
      rgb[1] *= tone * hue;
      rgb[2] *= tone * hue;
      const float lobule = 1.0f + 0.16f * g2 + 0.07f * g1;
      const float fat_rgb[3] = {kFatRgb[0] * lobule, kFatRgb[1] * lobule * (1.0f + 0.08f * c[kHue]),
                                kFatRgb[2] * lobule * (1.0f + 0.2f * c[kHue])};
      mix_into(rgb, fat_rgb, fat);
      mix_into(rgb, kCapillaryRgb, 0.35f * a4);
      mix_into(rgb, kArteryRgb, 0.18f * halo);
      mix_into(rgb, kSmallVesselRgb, 0.55f * a3);
      mix_into(rgb, kArteryRgb, 0.65f * a2);
      mix_into(rgb, kVeinRgb, 0.72f * a1);

      const std::size_t t = static_cast<std::size_t>(j) * static_cast<std::size_t>(L0.nx) + static_cast<std::size_t>(i);
      Texel& tx = L0.texels[t];
      auto u8 = [](float v01) { return static_cast<std::uint8_t>(255.0f * std::clamp(v01, 0.0f, 1.0f) + 0.5f); };
      tx.r = u8(std::sqrt(std::max(rgb[0], 0.0f)));
      tx.g = u8(std::sqrt(std::max(rgb[1], 0.0f)));
      tx.b = u8(std::sqrt(std::max(rgb[2], 0.0f)));
      tx.specular = u8(0.78f + 0.3f * c[kWet] * rough - 0.25f * fat);
      tx.vessel = u8(std::max(a1, std::max(a2, a3)));
      tx.smooth = u8(smooth);
      if (smooth > 0.5f) ++smooth_count;
      // Micro-relief (mm): the wet surface's fine undulation that breaks highlights into
      // sparkles, with vessels slightly raised.
      // Fat lobules bulge out of the surface.
      bump[t] = (0.05f * g1 + 0.07f * g2) * rough * (1.0f - 0.5f * fat) + 0.04f * a1 + 0.02f * a2 +
                fat * (0.25f + 0.08f * g2);
    }
    smooth_rows[static_cast<std::size_t>(j)] = smooth_count;
  });
  std::size_t smooth_total = 0;
  for (int c : smooth_rows) smooth_total += static_cast<std::size_t>(c);
  smooth_fraction_ = static_cast<double>(smooth_total) / static_cast<double>(nt);

  // Micro-relief slopes by central differences.
  const float inv2h = static_cast<float>(0.5 / texel_);
  const float scale = 127.0f / kSlopeRange;
  tbb::parallel_for(0, L0.ny, [&](int j) {
    const int jm = std::max(j - 1, 0), jp = std::min(j + 1, L0.ny - 1);
    for (int i = 0; i < L0.nx; ++i) {
      const int im = std::max(i - 1, 0), ip = std::min(i + 1, L0.nx - 1);
      const auto at = [&](int ii, int jj) {
        return bump[static_cast<std::size_t>(jj) * static_cast<std::size_t>(L0.nx) + static_cast<std::size_t>(ii)];
      };
      const float sx = (at(ip, j) - at(im, j)) * inv2h, sy = (at(i, jp) - at(i, jm)) * inv2h;
      Texel& tx = L0.texels[static_cast<std::size_t>(j) * static_cast<std::size_t>(L0.nx) + static_cast<std::size_t>(i)];
      tx.gx = static_cast<std::int8_t>(std::nearbyint(std::clamp(sx * scale, -127.0f, 127.0f)));
      tx.gy = static_cast<std::int8_t>(std::nearbyint(std::clamp(sy * scale, -127.0f, 127.0f)));
    }
  });
  levels_.push_back(std::move(L0));
}

void TissueTexture::build_mips() {
  // Box-filtered levels down to about 2 mm texels: enough for the farthest views.
  while (levels_.back().nx > 64 && levels_.back().ny > 64 && texel_ * std::pow(2.0, levels_.size()) <= 2.0) {
    const Level& src = levels_.back();
    Level dst;
    dst.nx = (src.nx + 1) / 2;
    dst.ny = (src.ny + 1) / 2;
    dst.inv_texel = src.inv_texel * 0.5f;
    dst.texels.resize(static_cast<std::size_t>(dst.nx) * static_cast<std::size_t>(dst.ny));
    tbb::parallel_for(0, dst.ny, [&](int j) {
      for (int i = 0; i < dst.nx; ++i) {
        int sum[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        for (int dj = 0; dj < 2; ++dj) {
          for (int di = 0; di < 2; ++di) {
            const int si = std::min(2 * i + di, src.nx - 1), sj = std::min(2 * j + dj, src.ny - 1);
            const Texel& s = src.texels[static_cast<std::size_t>(sj) * static_cast<std::size_t>(src.nx) + static_cast<std::size_t>(si)];
            sum[0] += s.r;
            sum[1] += s.g;
            sum[2] += s.b;
            sum[3] += s.specular;
            sum[4] += s.gx;
            sum[5] += s.gy;
            sum[6] += s.vessel;
            sum[7] += s.smooth;
          }
        }
        auto u8 = [](int v) { return static_cast<std::uint8_t>((v + 2) / 4); };
        auto s8 = [](int v) { return static_cast<std::int8_t>(v >= 0 ? (v + 2) / 4 : -((-v + 2) / 4)); };
        Texel& d = dst.texels[static_cast<std::size_t>(j) * static_cast<std::size_t>(dst.nx) + static_cast<std::size_t>(i)];
        d = {u8(sum[0]), u8(sum[1]), u8(sum[2]), u8(sum[3]), s8(sum[4]), s8(sum[5]), u8(sum[6]), u8(sum[7])};
      }
    });
    levels_.push_back(std::move(dst));
  }
}

const Texel& TissueTexture::texel_at(double x, double y) const {
  const Level& L = levels_.front();
  const int i = std::clamp(static_cast<int>(std::lround((x - x0_) / texel_)), 0, L.nx - 1);
  const int j = std::clamp(static_cast<int>(std::lround((y - y0_) / texel_)), 0, L.ny - 1);
  return L.texels[static_cast<std::size_t>(j) * static_cast<std::size_t>(L.nx) + static_cast<std::size_t>(i)];
}

Eigen::Vector3f TissueTexture::albedo(double x, double y) const {
  TextureSample s;
  lookup(static_cast<float>(x), static_cast<float>(y), 0.0f, s);
  return {s.rgb[0], s.rgb[1], s.rgb[2]};
}

float TissueTexture::vessel_weight(double x, double y) const { return texel_at(x, y).vessel / 255.0f; }
float TissueTexture::smooth_weight(double x, double y) const { return texel_at(x, y).smooth / 255.0f; }

}  // namespace qdslam::synth
