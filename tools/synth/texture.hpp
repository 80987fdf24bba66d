// Procedural tissue texture on the synthetic scene: organ base colours, multi-octave colour
// variation, branching vessel networks of several widths, fatty patches, micro-relief for the
// wet specular sheen, and deliberately low-texture (smooth, almost contrast-free) regions.
// The texture is a function of the world position of the surface point (3-D noise evaluated
// at (x, y, height(x, y))), precomputed once into mip-mapped maps over the floor's (x, y)
// domain so per-pixel shading costs a few bilinear fetches and is view-independent.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "tools/synth/scene.hpp"

namespace qdslam::synth {

// One texel. Albedo is linear RGB stored square-root encoded (precision in the darks).
struct Texel {
  std::uint8_t r, g, b;
  std::uint8_t specular;  // wetness, scales the highlight
  std::int8_t gx, gy;     // micro-relief slope d(bump)/dx, d(bump)/dy, scaled by kSlopeRange
  std::uint8_t vessel;    // vessel coverage (for tests and diagnostics)
  std::uint8_t smooth;    // weight of the low-texture region (for tests and diagnostics)
};

struct TextureSample {
  float rgb[3];  // linear albedo
  float specular;
  float gx, gy;  // micro-relief slope
};

class TissueTexture {
 public:
  static constexpr float kSlopeRange = 0.5f;

  // Builds the maps; texel_mm is the finest texel size (0.1 mm resolves the thinnest vessels
  // at the closest viewing distance).
  TissueTexture(const Scene& scene, std::uint64_t seed, double texel_mm = 0.1);

  // Bilinear lookup on mip level round(level) (level 0 = finest, clamped to what exists).
  [[gnu::always_inline]] void lookup(float x, float y, float level, TextureSample& out) const {
    // Clamps written so that NaN (a ray that missed, shaded only to be discarded) lands on 0.
    const float top = static_cast<float>(levels_.size() - 1);
    float lf = level + 0.5f;
    lf = lf > 0.0f ? lf : 0.0f;
    lf = lf < top ? lf : top;
    const Level& L = levels_[static_cast<std::size_t>(lf)];
    float u = (x - x0_) * L.inv_texel, v = (y - y0_) * L.inv_texel;
    u = u > 0.0f ? u : 0.0f;
    v = v > 0.0f ? v : 0.0f;
    u = u < static_cast<float>(L.nx - 1) ? u : static_cast<float>(L.nx - 1);
    v = v < static_cast<float>(L.ny - 1) ? v : static_cast<float>(L.ny - 1);
    int i = static_cast<int>(u), j = static_cast<int>(v);
    if (i > L.nx - 2) i = L.nx - 2;
    if (j > L.ny - 2) j = L.ny - 2;
    // Integer bilinear weights (8 fractional bits each): one conversion per channel.
    const int iu = static_cast<int>((u - static_cast<float>(i)) * 256.0f);
    const int iv = static_cast<int>((v - static_cast<float>(j)) * 256.0f);
    const Texel* t00 = &L.texels[static_cast<std::size_t>(j) * static_cast<std::size_t>(L.nx) + static_cast<std::size_t>(i)];
    const Texel* t10 = t00 + 1;
    const Texel* t01 = t00 + L.nx;
    const Texel* t11 = t01 + 1;
    const int w00 = (256 - iu) * (256 - iv), w10 = iu * (256 - iv), w01 = (256 - iu) * iv, w11 = iu * iv;
    auto mix = [&](auto field) {
      return static_cast<float>(w00 * (t00->*field) + w10 * (t10->*field) + w01 * (t01->*field) + w11 * (t11->*field));
    };
    constexpr float kInv = 1.0f / (255.0f * 65536.0f);
    const float r = mix(&Texel::r) * kInv, g = mix(&Texel::g) * kInv, b = mix(&Texel::b) * kInv;
    out.rgb[0] = r * r;
    out.rgb[1] = g * g;
    out.rgb[2] = b * b;
    out.specular = mix(&Texel::specular) * kInv;
    constexpr float kSlope = kSlopeRange / (127.0f * 65536.0f);
    out.gx = mix(&Texel::gx) * kSlope;
    out.gy = mix(&Texel::gy) * kSlope;
  }

  // Level-0 values at (x, y), for the mesh colours and for tests.
  Eigen::Vector3f albedo(double x, double y) const;
  float vessel_weight(double x, double y) const;
  float smooth_weight(double x, double y) const;

  double texel() const { return texel_; }
  int level_count() const { return static_cast<int>(levels_.size()); }
  // Fraction of the floor's area whose smooth weight exceeds 0.5.
  double smooth_fraction() const { return smooth_fraction_; }

 private:
  struct Level {
    int nx = 0, ny = 0;
    float inv_texel = 1.0f;
    std::vector<Texel> texels;
  };
  const Texel& texel_at(double x, double y) const;
  void build(const Scene& scene, std::uint64_t seed);
  void build_mips();

  double texel_ = 0.1;
  float x0_ = 0, y0_ = 0;
  std::vector<Level> levels_;
  double smooth_fraction_ = 0.0;
};

// Linear [0, 1] -> sRGB-encoded 8-bit.
std::uint8_t linear_to_srgb8(float v);

}  // namespace qdslam::synth
