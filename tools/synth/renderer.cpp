// Shading, supersampling, sensor model, exact depth and vertex visibility of the synthetic
// laparoscope.
#include "tools/synth/renderer.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <limits>
#include <string>

#include "core/base/error.hpp"
#include "tools/synth/camera_model.hpp"
#include "tools/synth/noise.hpp"
#include "tools/synth/shading.hpp"

namespace qdslam::synth {
namespace {

// Pixels whose centre ray catches this much specular radiance are supersampled.
constexpr float kSpecSupersample = 0.15f;
// Radiance of a white Lambertian patch facing the camera at the median viewing distance.
constexpr double kMidExposure = 1.6;
constexpr float kToneRange = 16.0f;
constexpr int kToneEntries = 8192;


}  // namespace

Renderer::Renderer(const Scene& scene, const TissueTexture& texture, const CameraIntrinsics& k,
                   const RenderOptions& options)
    : scene_(&scene), texture_(&texture), k_(k), options_(options),
      smoke_noise_(hash_combine(options.seed, 0x5300e)), rasterizer_(scene) {
  if (options.supersample < 1 || options.supersample > 4) {
    throw ConfigError("--supersample " + std::to_string(options.supersample) + " is out of the allowed range [1, 4]");
  }
  if (!(options.noise_sigma >= 0.0 && options.noise_sigma <= 50.0)) {
    throw ConfigError("--noise " + std::to_string(options.noise_sigma) + " is out of the allowed range [0, 50]");
  }
  if (!(options.exposure > 0.0) || !std::isfinite(options.exposure)) {
    throw ConfigError("exposure " + std::to_string(options.exposure) + " must be positive and finite");
  }
  if (k.width < 1 || k.height < 1 || !(k.fx > 0) || !(k.fy > 0)) throw ConfigError("camera intrinsics are not valid");

  const int S = options.supersample, W = k.width, H = k.height;
  const int Ws = W * S, Hs = H * S;
  distorted_ = std::any_of(k.dist.begin(), k.dist.end(), [](double d) { return d != 0.0; });
  if (!distorted_) {
    raster_ = {W, H, k.fx, k.fy, k.cx, k.cy};
  } else {
    // Each ray is the exact undistortion of its distorted pixel position; the raster grid is
    // a pinhole image covering all of them at least as densely as the pixel centres lie.
    sample_ray_.resize(static_cast<std::size_t>(Ws) * static_cast<std::size_t>(Hs) * 2);
    centre_ray_.resize(static_cast<std::size_t>(W) * static_cast<std::size_t>(H) * 2);
    std::atomic<bool> failed{false};
    // Grid cell x of a grid with `step` pixels per cell is centred on pixel (x + 0.5) * step - 0.5.
    auto undistort_rows = [&](int rows, int cols, double step, std::vector<float>& out) {
      tbb::parallel_for(0, rows, [&](int y) {
        for (int x = 0; x < cols; ++x) {
          const double u = (x + 0.5) * step - 0.5;
          const double v = (y + 0.5) * step - 0.5;
          const auto xn = undistort_normalized(k.dist, {(u - k.cx) / k.fx, (v - k.cy) / k.fy});
          const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(cols) + static_cast<std::size_t>(x)) * 2;
          if (!xn) {
            failed = true;
            continue;
          }
          out[i] = static_cast<float>(xn->x());
          out[i + 1] = static_cast<float>(xn->y());
        }
      });
    };
    undistort_rows(Hs, Ws, 1.0 / S, sample_ray_);
    undistort_rows(H, W, 1.0, centre_ray_);
    if (failed) {
      throw ConfigError("--distortion " + std::to_string(k.dist[0]) + "," + std::to_string(k.dist[1]) + "," +
                        std::to_string(k.dist[2]) + "," + std::to_string(k.dist[3]) + "," + std::to_string(k.dist[4]) +
                        ": the model cannot be inverted over the whole image (it folds over); use smaller coefficients");
    }
    float xmin = 1e30f, xmax = -1e30f, ymin = 1e30f, ymax = -1e30f, step_min = 1e30f;
    for (int y = 0; y < Hs; ++y) {
      for (int x = 0; x < Ws; ++x) {
        const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(Ws) + static_cast<std::size_t>(x)) * 2;
        const float rx = sample_ray_[i], ry = sample_ray_[i + 1];
        xmin = std::min(xmin, rx);
        xmax = std::max(xmax, rx);
        ymin = std::min(ymin, ry);
        ymax = std::max(ymax, ry);
      }
    }
    for (int y = 0; y < H; ++y) {
      for (int x = 0; x < W; ++x) {
        const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)) * 2;
        const float rx = centre_ray_[i], ry = centre_ray_[i + 1];
        if (x + 1 < W) step_min = std::min(step_min, std::hypot(centre_ray_[i + 2] - rx, centre_ray_[i + 3] - ry));
        if (y + 1 < H) {
          const std::size_t j = i + static_cast<std::size_t>(W) * 2;
          step_min = std::min(step_min, std::hypot(centre_ray_[j] - rx, centre_ray_[j + 1] - ry));
        }
      }
    }
    const double f = std::max(1.0 / step_min, std::max(k.fx, k.fy));
    raster_.fx = raster_.fy = f;
    raster_.cx = -xmin * f + 2.0;
    raster_.cy = -ymin * f + 2.0;
    raster_.width = static_cast<int>(std::ceil((xmax - xmin) * f)) + 5;
    raster_.height = static_cast<int>(std::ceil((ymax - ymin) * f)) + 5;
    if (raster_.width > 8192 || raster_.height > 8192) {
      throw ConfigError("--distortion is too strong: rendering it would need a " + std::to_string(raster_.width) + "x" +
                        std::to_string(raster_.height) + " internal raster (limit 8192)");
    }
    centre_raster_.resize(static_cast<std::size_t>(W) * static_cast<std::size_t>(H));
    for (std::size_t p = 0; p < centre_raster_.size(); ++p) {
      const int rx = std::clamp(static_cast<int>(std::lround(f * centre_ray_[2 * p] + raster_.cx)), 0, raster_.width - 1);
      const int ry = std::clamp(static_cast<int>(std::lround(f * centre_ray_[2 * p + 1] + raster_.cy)), 0, raster_.height - 1);
      centre_raster_[p] = {rx, ry};
    }
  }

  // Vignetting (lens and light-cone fall-off) and the scope's field stop.
  vignette_.resize(static_cast<std::size_t>(W) * static_cast<std::size_t>(H));
  const double half_diag2 = 0.25 * (static_cast<double>(W) * W + static_cast<double>(H) * H);
  const double stop_radius = 0.53 * std::min(W, H);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const double d2 = (x - k.cx) * (x - k.cx) + (y - k.cy) * (y - k.cy);
      const double rho2 = d2 / half_diag2;
      double g = options.vignetting ? 1.0 - 0.68 * rho2 + 0.16 * rho2 * rho2 : 1.0;
      if (options.circular_fov) g *= std::clamp(stop_radius - std::sqrt(d2) + 0.5, 0.0, 1.0);
      vignette_[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)] = static_cast<float>(g);
    }
  }

  // Sensor response: a soft shoulder (1 - exp(-x)) so highlights saturate gracefully, then sRGB.
  tone_lut_.resize(kToneEntries + 1);
  tone_lut_scale_ = kToneEntries / kToneRange;
  for (int i = 0; i <= kToneEntries; ++i) {
    const double x = i / static_cast<double>(tone_lut_scale_);
    const double y = 1.0 - std::exp(-x);
    const double s = y <= 0.0031308 ? 12.92 * y : 1.055 * std::pow(y, 1.0 / 2.4) - 0.055;
    tone_lut_[static_cast<std::size_t>(i)] = static_cast<float>(255.0 * s);
  }
}

double Renderer::auto_exposure(const Scene& scene, const Trajectory& poses) {
  std::vector<double> d;
  for (const auto& p : poses) {
    const Eigen::Vector3d dir = p.T_w_c.linear().col(2);
    if (auto t = scene.raycast(p.T_w_c.translation(), dir)) d.push_back(*t);
  }
  double ref = 100.0;
  if (!d.empty()) {
    auto mid = d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2);
    std::nth_element(d.begin(), mid, d.end());
    ref = *mid;
  }
  return kMidExposure * ref * ref;
}

void Renderer::rasterize(const SE3d& T_w_c, float breathing_mm) {
  if (vis_valid_ && vis_pose_.matrix() == T_w_c.matrix() && vis_breathing_ == breathing_mm) return;
  rasterizer_.render(T_w_c, raster_, vis_, breathing_mm);
  vis_pose_ = T_w_c;
  vis_breathing_ = breathing_mm;
  vis_valid_ = true;
}

ShadingContext Renderer::shading_context(const SE3d& T_w_c) const {
  ShadingContext c;
  c.R = T_w_c.linear().cast<float>();
  c.inv_texel_log2 = static_cast<float>(-std::log2(texture_->texel()));
  c.exposure = static_cast<float>(options_.exposure);
  c.faces = scene_->mesh().faces.data();
  c.camera = rasterizer_.camera_vertices().data();
  c.world = rasterizer_.world_vertices().data();
  c.normals = scene_->mesh().normals.data();
  c.texture = texture_;
  return c;
}

void Renderer::accumulate_radiance(const SE3d& T_w_c, float breathing_mm, std::vector<float>& accum) {
  rasterize(T_w_c, breathing_mm);
  const ShadingContext ctx = shading_context(T_w_c);
  const int S = options_.supersample, W = k_.width, H = k_.height;
  const float pixel_fp = static_cast<float>(1.0 / std::sqrt(k_.fx * k_.fy));
  const float sample_fp = pixel_fp / static_cast<float>(S);
  const int RW = raster_.width, RH = raster_.height;
  float sub[4];  // sub-pixel sample offsets, the pixel centre at 0
  for (int a = 0; a < S; ++a) sub[a] = (static_cast<float>(a) + 0.5f) / static_cast<float>(S) - 0.5f;
  const float weight = 1.0f / static_cast<float>(S * S);
  const int Ws = W * S;
  const auto kx = static_cast<float>(k_.cx), ky = static_cast<float>(k_.cy);
  const auto ifx = static_cast<float>(1.0 / k_.fx), ify = static_cast<float>(1.0 / k_.fy);

  auto raster_cell = [&](int x, int y) {
    if (!distorted_) return std::array<int, 2>{x, y};
    return centre_raster_[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)];
  };
  auto centre_ray = [&](int x, int y, float& dx, float& dy) {
    if (!distorted_) {
      dx = (static_cast<float>(x) - kx) * ifx;
      dy = (static_cast<float>(y) - ky) * ify;
    } else {
      const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)) * 2;
      dx = centre_ray_[i];
      dy = centre_ray_[i + 1];
    }
  };
  // Candidate faces for rays through pixel (x, y): its raster cell first, then the 3 x 3
  // neighbourhood.
  auto candidates = [&](int x, int y, std::int32_t* faces) {
    const auto [rx, ry] = raster_cell(x, y);
    int n = 0;
    faces[n++] = vis_.face[static_cast<std::size_t>(ry) * static_cast<std::size_t>(RW) + static_cast<std::size_t>(rx)];
    for (int oy = -1; oy <= 1; ++oy)
      for (int ox = -1; ox <= 1; ++ox) {
        const int qx = rx + ox, qy = ry + oy;
        if ((ox || oy) && qx >= 0 && qy >= 0 && qx < RW && qy < RH)
          faces[n++] = vis_.face[static_cast<std::size_t>(qy) * static_cast<std::size_t>(RW) + static_cast<std::size_t>(qx)];
      }
    return n;
  };
  auto sub_ray = [&](int x, int y, int a, int b, float& dx, float& dy) {
    if (!distorted_) {
      dx = (static_cast<float>(x) + sub[a] - kx) * ifx;
      dy = (static_cast<float>(y) + sub[b] - ky) * ify;
    } else {
      const std::size_t s = static_cast<std::size_t>(y * S + b) * static_cast<std::size_t>(Ws) + static_cast<std::size_t>(x * S + a);
      dx = sample_ray_[2 * s];
      dy = sample_ray_[2 * s + 1];
    }
  };
  const int per_pixel = S * S;

  tbb::parallel_for(tbb::blocked_range<int>(0, H), [&](const tbb::blocked_range<int>& rows) {
    BatchShader centres, samples;
    std::vector<std::int32_t> row_face(static_cast<std::size_t>(W));
    for (int y = rows.begin(); y != rows.end(); ++y) {
      float* out_row = &accum[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) * 3];
      centres.clear();
      samples.clear();
      // All S x S samples of pixel x go to the sample batch, on the pixel's own face first.
      auto supersample = [&](int x, std::int32_t face) {
        for (int b = 0; b < S; ++b)
          for (int a = 0; a < S; ++a) {
            float dx, dy;
            sub_ray(x, y, a, b, dx, dy);
            samples.add(dx, dy, face, x * per_pixel + b * S + a);
          }
      };
      for (int x = 0; x < W; ++x) {
        const auto [rx, ry] = raster_cell(x, y);
        const std::size_t rc = static_cast<std::size_t>(ry) * static_cast<std::size_t>(RW) + static_cast<std::size_t>(rx);
        const float iz0 = vis_.inv_z[rc];
        row_face[static_cast<std::size_t>(x)] = vis_.face[rc];
        // Adaptive anti-aliasing: pixels on a silhouette (a depth jump to a 4-neighbour) are
        // supersampled; the others get one ray through the centre with the pixel-sized mip.
        bool edge = false;
        if (S > 1) {
          const int nbr[4][2] = {{rx - 1, ry}, {rx + 1, ry}, {rx, ry - 1}, {rx, ry + 1}};
          for (const auto& q : nbr) {
            if (q[0] < 0 || q[1] < 0 || q[0] >= RW || q[1] >= RH) continue;
            const float iz = vis_.inv_z[static_cast<std::size_t>(q[1]) * static_cast<std::size_t>(RW) + static_cast<std::size_t>(q[0])];
            const float lo = std::min(iz, iz0), hi = std::max(iz, iz0);
            edge = edge || (lo <= 0.0f ? hi > 0.0f : hi > 1.02f * lo);
          }
        }
        if (edge) {
          supersample(x, vis_.face[rc]);
        } else if (vis_.face[rc] >= 0) {
          float dx, dy;
          centre_ray(x, y, dx, dy);
          centres.add(dx, dy, vis_.face[rc], x);
        }
      }
      std::int32_t faces[9];
      centres.shade(ctx, pixel_fp);
      for (std::size_t k = 0; k < centres.size(); ++k) {
        const int x = centres.tag(k);
        float rgb[3] = {centres.rgb(k)[0], centres.rgb(k)[1], centres.rgb(k)[2]};
        float spec = centres.specular(k);
        if (centres.missed(k)) {
          float dx, dy;
          centre_ray(x, y, dx, dy);
          spec = shade_ray(ctx, dx, dy, faces, candidates(x, y, faces), pixel_fp, rgb);
        }
        // A highlight's sparkle needs the finer samples.
        if (S > 1 && spec > kSpecSupersample) {
          supersample(x, row_face[static_cast<std::size_t>(x)]);
          continue;
        }
        for (int c = 0; c < 3; ++c) out_row[3 * x + c] += rgb[c];
      }
      samples.shade(ctx, sample_fp);
      for (std::size_t k = 0; k < samples.size(); ++k) {
        const int tag = samples.tag(k), x = tag / per_pixel, a = tag % S, b = (tag % per_pixel) / S;
        float rgb[3] = {samples.rgb(k)[0], samples.rgb(k)[1], samples.rgb(k)[2]};
        if (samples.missed(k)) {
          float dx, dy;
          sub_ray(x, y, a, b, dx, dy);
          shade_ray(ctx, dx, dy, faces, candidates(x, y, faces), sample_fp, rgb);
        }
        for (int c = 0; c < 3; ++c) out_row[3 * x + c] += rgb[c] * weight;
      }
    }
  });
}

cv::Mat Renderer::render(std::span<const SE3d> poses, std::uint64_t frame_index) {
  return render(poses, {}, SensorState{}, frame_index, nullptr);
}

cv::Mat Renderer::render(std::span<const SE3d> poses, std::span<const SceneState> states, const SensorState& sensor,
                         std::uint64_t frame_index, cv::Mat* instrument_mask) {
  if (poses.empty()) throw InputError("Renderer::render needs at least one pose");
  if (!states.empty() && states.size() != poses.size()) throw InputError("Renderer::render needs one scene state per pose");
  const int W = k_.width, H = k_.height;
  const std::size_t n_px = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  std::vector<float>& accum = accum_;
  accum.assign(n_px * 3, 0.0f);
  if (instrument_mask) *instrument_mask = cv::Mat(H, W, CV_8U, cv::Scalar(0));
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const SE3d& T = poses[k];
    const SceneState* state = states.empty() ? nullptr : &states[k];
    const float breathing = state ? state->breathing_mm : 0.0f;
    const bool overlays = glints_ || (state && !state->instruments.empty());
    if (!overlays) {
      accumulate_radiance(T, breathing, accum);
      continue;
    }
    // Overlays act on one exposure's radiance, so that instruments cover only their own
    // sub-frame of a motion-blurred frame.
    pose_accum_.assign(n_px * 3, 0.0f);
    accumulate_radiance(T, breathing, pose_accum_);
    if (glints_) add_glints(T, breathing, pose_accum_);
    if (state && !state->instruments.empty()) {
      composite_instruments(T, state->instruments, pose_accum_, k + 1 == poses.size() ? instrument_mask : nullptr);
    }
    for (std::size_t i = 0; i < accum.size(); ++i) accum[i] += pose_accum_[i];
  }
  const float scale = 1.0f / static_cast<float>(poses.size());
  const float gain = sensor.gain;
  const bool smoky = sensor.smoke > 0.0f;
  // The veil: smoke lit by the scope's own light, a little warmer than white, about as
  // bright as well-exposed tissue.
  constexpr float kVeil[3] = {0.95f, 0.93f, 0.88f};
  cv::Mat out(H, W, CV_8UC3);
  const std::uint64_t frame_key = hash_combine(options_.seed, frame_index);
  tbb::parallel_for(0, H, [&](int y) {
    cv::Mat noise(1, W * 3, CV_32F, cv::Scalar(0));
    if (options_.noise_sigma > 0.0) {
      cv::RNG rng(hash_combine(frame_key, static_cast<std::uint64_t>(y)) | 1u);
      rng.fill(noise, cv::RNG::NORMAL, 0.0, options_.noise_sigma);
    }
    const float* nz = noise.ptr<float>(0);
    std::uint8_t* row = out.ptr<std::uint8_t>(y);
    for (int x = 0; x < W; ++x) {
      const std::size_t p = static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x);
      const float g = vignette_[p] * scale * gain;
      float veil = 0.0f;
      if (smoky) {
        float density = smoke_density(x, y, sensor.time);
        if (sensor.smoke_fill > 0.0f) density += (1.0f - density) * sensor.smoke_fill;
        veil = sensor.smoke * density;
      }
      for (int c = 0; c < 3; ++c) {
        float lin = accum[p * 3 + static_cast<std::size_t>(c)] * g;
        if (smoky) lin = lin * (1.0f - veil) + veil * kVeil[c] * vignette_[p] * gain;
        float fi = std::min(lin * tone_lut_scale_, static_cast<float>(kToneEntries) - 1.0f);
        fi = std::max(fi, 0.0f);
        const int i = static_cast<int>(fi);
        const float fr = fi - static_cast<float>(i);
        const float v = tone_lut_[static_cast<std::size_t>(i)] * (1.0f - fr) + tone_lut_[static_cast<std::size_t>(i) + 1] * fr +
                        nz[3 * x + c];
        // OpenCV images are BGR.
        row[3 * x + (2 - c)] = static_cast<std::uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
      }
    }
  });
  return out;
}

std::optional<float> Renderer::exact_depth(float dx, float dy, int rx, int ry) const {
  const auto& faces = scene_->mesh().faces;
  const auto& cv = rasterizer_.camera_vertices();
  std::int32_t seen[16];
  int n_seen = 0;
  float best = std::numeric_limits<float>::infinity();
  bool any_face = false;
  const Eigen::Vector3f d(dx, dy, 1.0f);
  for (int y = ry - 1; y <= ry + 2; ++y) {
    for (int x = rx - 1; x <= rx + 2; ++x) {
      if (x < 0 || y < 0 || x >= raster_.width || y >= raster_.height) continue;
      const std::int32_t f = vis_.face[static_cast<std::size_t>(y) * static_cast<std::size_t>(raster_.width) + static_cast<std::size_t>(x)];
      if (f < 0 || std::find(seen, seen + n_seen, f) != seen + n_seen) continue;
      seen[n_seen++] = f;
      any_face = true;
      const Eigen::Vector3i& F = faces[static_cast<std::size_t>(f)];
      const CameraVertex& A = cv[static_cast<std::size_t>(F[0])];
      const CameraVertex& B = cv[static_cast<std::size_t>(F[1])];
      const CameraVertex& C = cv[static_cast<std::size_t>(F[2])];
      const Eigen::Vector3f a(A.x, A.y, A.z);
      const Eigen::Vector3f e1 = Eigen::Vector3f(B.x, B.y, B.z) - a, e2 = Eigen::Vector3f(C.x, C.y, C.z) - a;
      const Eigen::Vector3f p = d.cross(e2);
      const float det = e1.dot(p);
      if (std::abs(det) < 1e-12f) continue;
      const float inv = 1.0f / det;
      const Eigen::Vector3f s = -a;
      const Eigen::Vector3f q = s.cross(e1);
      const float u = s.dot(p) * inv, v = d.dot(q) * inv;
      constexpr float kEps = 1e-5f;
      if (u < -kEps || v < -kEps || u + v > 1.0f + kEps) continue;
      const float t = e2.dot(q) * inv;
      if (t > 0.0f && t < best) best = t;
    }
  }
  if (std::isfinite(best)) return best;
  if (!any_face) return std::nullopt;
  // A sliver between raster samples: fall back to the exact heightfield traversal.
  const Eigen::Vector3d dw = vis_pose_.linear() * Eigen::Vector3d(dx, dy, 1.0);
  if (auto t = scene_->raycast(vis_pose_.translation(), dw)) return static_cast<float>(*t);
  return std::nullopt;
}

cv::Mat Renderer::depth(const SE3d& T_w_c) {
  rasterize(T_w_c, 0.0f);
  const int W = k_.width, H = k_.height;
  cv::Mat out(H, W, CV_32F, cv::Scalar(0));
  tbb::parallel_for(0, H, [&](int y) {
    float* row = out.ptr<float>(y);
    for (int x = 0; x < W; ++x) {
      float dx, dy;
      if (!distorted_) {
        dx = static_cast<float>((x - k_.cx) / k_.fx);
        dy = static_cast<float>((y - k_.cy) / k_.fy);
      } else {
        const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)) * 2;
        dx = centre_ray_[i];
        dy = centre_ray_[i + 1];
      }
      const double X = raster_.fx * dx + raster_.cx, Y = raster_.fy * dy + raster_.cy;
      const auto z = exact_depth(dx, dy, static_cast<int>(std::floor(X)), static_cast<int>(std::floor(Y)));
      row[x] = z ? *z : 0.0f;
    }
  });
  return out;
}

void Renderer::add_views(const SE3d& T_w_c, std::vector<std::uint32_t>& views, const cv::Mat* occluded) {
  rasterize(T_w_c, 0.0f);
  const auto& blocks = scene_->blocks();
  const auto& cv = rasterizer_.camera_vertices();
  const auto& wv = rasterizer_.world_vertices();
  const auto& normals = scene_->mesh().normals;
  const auto& visible = rasterizer_.visible_blocks();
  const int nx = scene_->grid_nx(), ny = scene_->grid_ny();
  const Eigen::Vector3f centre = T_w_c.translation().cast<float>();
  const double W = k_.width, H = k_.height;
  const double stop_radius = 0.53 * std::min(W, H);
  tbb::parallel_for(std::size_t{0}, visible.size(), [&](std::size_t k) {
    const MeshBlock& blk = blocks[static_cast<std::size_t>(visible[k])];
    // Each vertex belongs to exactly one block (half-open ranges, closed at the grid's end).
    const int i_end = blk.cell_i1 == nx - 1 ? blk.cell_i1 : blk.cell_i1 - 1;
    const int j_end = blk.cell_j1 == ny - 1 ? blk.cell_j1 : blk.cell_j1 - 1;
    for (int j = blk.cell_j0; j <= j_end; ++j) {
      for (int i = blk.cell_i0; i <= i_end; ++i) {
        const auto v = static_cast<std::size_t>(j) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(i);
        const CameraVertex& c = cv[v];
        if (!(c.z >= Rasterizer::kNear)) continue;
        if (normals[v].dot(centre - wv[v]) <= 0.0f) continue;
        const Eigen::Vector2d xd = distort_normalized(k_.dist, {static_cast<double>(c.x) / c.z, static_cast<double>(c.y) / c.z});
        const double u = k_.fx * xd.x() + k_.cx, w = k_.fy * xd.y() + k_.cy;
        if (u < -0.5 || w < -0.5 || u >= W - 0.5 || w >= H - 0.5) continue;
        if (options_.circular_fov && std::hypot(u - k_.cx, w - k_.cy) > stop_radius) continue;
        if (occluded && occluded->at<std::uint8_t>(static_cast<int>(std::lround(w)), static_cast<int>(std::lround(u)))) continue;
        const int rx = static_cast<int>(std::floor(c.sx)), ry = static_cast<int>(std::floor(c.sy));
        float zmax = 0.0f;
        for (int yy = ry; yy <= ry + 1; ++yy) {
          for (int xx = rx; xx <= rx + 1; ++xx) {
            if (xx < 0 || yy < 0 || xx >= raster_.width || yy >= raster_.height) continue;
            const float iz = vis_.inv_z[static_cast<std::size_t>(yy) * static_cast<std::size_t>(raster_.width) + static_cast<std::size_t>(xx)];
            if (iz > 0.0f) zmax = std::max(zmax, 1.0f / iz);
          }
        }
        if (zmax > 0.0f && c.z <= zmax * 1.01f + 0.05f) ++views[v];
      }
    }
  });
}

}  // namespace qdslam::synth
