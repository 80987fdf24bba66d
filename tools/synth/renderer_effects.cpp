// The renderer's clinical-realism overlays: glints splatted onto the tissue radiance,
// instruments composited over it (with their coverage mask), and the smoke veil's pattern.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "tools/synth/camera_model.hpp"
#include "tools/synth/renderer.hpp"

namespace qdslam::synth {
namespace {

// Peak radiance of a fully lit glint per unit of exposure / r^2: several times the sensor's
// range, so a flash saturates and blooms.
constexpr float kGlintRadiance = 14.0f;
constexpr int kGlintRadiusPx = 3;

}  // namespace

void Renderer::sample_ray(int x, int y, int a, int b, float& dx, float& dy) const {
  const int S = options_.supersample;
  if (!distorted_) {
    const float off_a = (static_cast<float>(a) + 0.5f) / static_cast<float>(S) - 0.5f;
    const float off_b = (static_cast<float>(b) + 0.5f) / static_cast<float>(S) - 0.5f;
    dx = static_cast<float>((x + off_a - k_.cx) / k_.fx);
    dy = static_cast<float>((y + off_b - k_.cy) / k_.fy);
    return;
  }
  const std::size_t s = static_cast<std::size_t>(y * S + b) * static_cast<std::size_t>(k_.width * S) +
                        static_cast<std::size_t>(x * S + a);
  dx = sample_ray_[2 * s];
  dy = sample_ray_[2 * s + 1];
}

void Renderer::add_glints(const SE3d& T_w_c, float breathing_mm, std::vector<float>& accum) const {
  const SE3d T_c_w = T_w_c.inverse();
  const Eigen::Matrix3f R = T_c_w.linear().cast<float>();
  const Eigen::Vector3f t = T_c_w.translation().cast<float>();
  const Eigen::Vector3f centre = T_w_c.translation().cast<float>();
  const int W = k_.width, H = k_.height;
  const auto exposure = static_cast<float>(options_.exposure);
  for (int b : rasterizer_.visible_blocks()) {
    for (const GlintSite& s : glints_->block_sites(b)) {
      const Eigen::Vector3f pw = s.p + breathing_mm * s.breath;
      Eigen::Vector3f l = centre - pw;
      const float dist = l.norm();
      l /= dist;
      const float f = GlintField::flash(s, l);
      if (f <= 0.0f) continue;
      const Eigen::Vector3f pc = R * pw + t;
      if (!(pc.z() >= Rasterizer::kNear)) continue;
      // Hidden behind other tissue? Compare with the visibility buffer around its raster cell.
      const double rxf = raster_.fx * pc.x() / pc.z() + raster_.cx, ryf = raster_.fy * pc.y() / pc.z() + raster_.cy;
      if (!(rxf >= 0.0 && ryf >= 0.0 && rxf < raster_.width - 1 && ryf < raster_.height - 1)) continue;
      const int rx = static_cast<int>(rxf), ry = static_cast<int>(ryf);
      float zmax = 0.0f;
      for (int yy = ry; yy <= ry + 1; ++yy)
        for (int xx = rx; xx <= rx + 1; ++xx) {
          const float iz = vis_.inv_z[static_cast<std::size_t>(yy) * static_cast<std::size_t>(raster_.width) + static_cast<std::size_t>(xx)];
          if (iz > 0.0f) zmax = std::max(zmax, 1.0f / iz);
        }
      if (!(zmax > 0.0f && pc.z() <= zmax * 1.005f + 0.3f)) continue;
      const Eigen::Vector2d xd = distort_normalized(k_.dist, {pc.x() / pc.z(), pc.y() / pc.z()});
      const double u = k_.fx * xd.x() + k_.cx, v = k_.fy * xd.y() + k_.cy;
      const float peak = kGlintRadiance * f * exposure / (dist * dist);
      // Brighter flashes bloom wider.
      const float sigma = s.sigma_px * (0.75f + 0.5f * f);
      const float inv2s2 = 1.0f / (2.0f * sigma * sigma);
      const int u0 = static_cast<int>(std::lround(u)), v0 = static_cast<int>(std::lround(v));
      for (int y = std::max(0, v0 - kGlintRadiusPx); y <= std::min(H - 1, v0 + kGlintRadiusPx); ++y) {
        for (int x = std::max(0, u0 - kGlintRadiusPx); x <= std::min(W - 1, u0 + kGlintRadiusPx); ++x) {
          const auto d2 = static_cast<float>((x - u) * (x - u) + (y - v) * (y - v));
          const float e = peak * std::exp(-d2 * inv2s2);
          if (e < 1e-3f) continue;
          float* px = &accum[(static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)) * 3];
          px[0] += e;
          px[1] += e;
          px[2] += e;
        }
      }
    }
  }
}

void Renderer::composite_instruments(const SE3d& T_w_c, const std::vector<Instrument>& instruments,
                                     std::vector<float>& accum, cv::Mat* mask) const {
  const SE3d T_c_w = T_w_c.inverse();
  const Eigen::Matrix3f R = T_c_w.linear().cast<float>();
  const Eigen::Vector3f t = T_c_w.translation().cast<float>();
  std::vector<Capsule> parts;
  for (const Instrument& ins : instruments)
    for (Capsule c : ins.parts) {
      c.a = R * c.a + t;
      c.b = R * c.b + t;
      parts.push_back(c);
    }
  const int S = options_.supersample, W = k_.width, H = k_.height;
  // The box is in the pinhole image of the undistorted rays; a pixel is tested when its
  // centre ray falls inside it, widened by a pixel's width for its samples.
  const InstrumentCaster caster(std::move(parts), k_.fx, k_.fy, k_.cx, k_.cy, 2.0);
  if (caster.empty()) return;
  const int y_begin = distorted_ ? 0 : std::max(0, caster.y0()), y_end = distorted_ ? H : std::min(H, caster.y1() + 1);
  if (y_begin >= y_end) return;
  const auto exposure = static_cast<float>(options_.exposure);
  const float weight = 1.0f / static_cast<float>(S * S);
  tbb::parallel_for(y_begin, y_end, [&](int y) {
    for (int x = 0; x < W; ++x) {
      float dx, dy;
      if (distorted_) {
        const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)) * 2;
        dx = centre_ray_[i];
        dy = centre_ray_[i + 1];
      } else {
        dx = static_cast<float>((x - k_.cx) / k_.fx);
        dy = static_cast<float>((y - k_.cy) / k_.fy);
      }
      const double pu = k_.fx * dx + k_.cx, pv = k_.fy * dy + k_.cy;
      if (pu < caster.x0() || pu > caster.x1() || pv < caster.y0() || pv > caster.y1()) continue;
      // The tissue behind: an instrument sample counts only where it is nearer.
      const std::size_t p = static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x);
      const auto [rx, ry] = distorted_ ? centre_raster_[p] : std::array<int, 2>{x, y};
      const float iz = vis_.inv_z[static_cast<std::size_t>(ry) * static_cast<std::size_t>(raster_.width) + static_cast<std::size_t>(rx)];
      const float tissue_z = iz > 0.0f ? 1.0f / iz : 1e30f;
      int covered = 0;
      float radiance = 0.0f;
      for (int b = 0; b < S; ++b)
        for (int a = 0; a < S; ++a) {
          float sx, sy;
          sample_ray(x, y, a, b, sx, sy);
          if (auto hit = caster.cast(sx, sy, exposure); hit && hit->z < tissue_z) {
            ++covered;
            radiance += hit->radiance;
          }
        }
      if (covered == 0) continue;
      const float keep = 1.0f - static_cast<float>(covered) * weight;
      float* px = &accum[p * 3];
      // Steel is a touch bluer than the warm tissue light it reflects.
      px[0] = px[0] * keep + radiance * weight * 0.96f;
      px[1] = px[1] * keep + radiance * weight;
      px[2] = px[2] * keep + radiance * weight * 1.03f;
      if (mask) mask->at<std::uint8_t>(y, x) = 255;
    }
  });
}

float Renderer::smoke_density(int x, int y, double time) const {
  // Billows a third of the image wide drifting slowly upwards; densest in the middle, never
  // quite clear anywhere while an episode lasts.
  const float s = 3.0f / static_cast<float>(k_.width);
  const float n = smoke_noise_.fbm(static_cast<float>(x) * s, static_cast<float>(y) * s + 0.15f * static_cast<float>(time),
                                   0.25f * static_cast<float>(time), 3);
  return std::clamp(0.6f + 0.9f * n, 0.15f, 1.0f);
}

}  // namespace qdslam::synth
