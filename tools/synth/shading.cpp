// Shading of rays on mesh triangles: intersection, interpolation, texture and lighting.
// The per-ray arithmetic lives in small inline functions used by both the scalar and the
// batched path, the batched path running each stage over stack arrays that cannot alias,
// which lets the compiler vectorise it.
#include "tools/synth/shading.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>

namespace qdslam::synth {
namespace {

// Wet tissue: a sharp mirror-like lobe plus a broad sheen.
constexpr float kSpecSharp = 2.4f;
constexpr float kSpecBroad = 0.10f;
constexpr float kAmbient = 0.02f;
constexpr int kChunk = 64;
// Barycentric slack within which a ray counts as inside its triangle: the rasteriser's fixed
// point and the float intersection disagree by about this much on shared edges, and
// extrapolating the triangle's plane that far is exact to well under a micrometre.
constexpr float kMissTolerance = 1e-3f;

// Value-returning max (a branch-free max instruction, so the batched loops vectorise) and clamp.
inline float max_f(float a, float b) { return a > b ? a : b; }
inline float min_f(float a, float b) { return a < b ? a : b; }
inline float clamp_f(float v, float lo, float hi) { return min_f(max_f(v, lo), hi); }

float fast_log2(float x) {
  // Exponent plus linear mantissa: within 0.09 of log2, ample for picking a mip level.
  return static_cast<float>(std::bit_cast<std::int32_t>(x)) * (1.0f / 8388608.0f) - 127.0f;
}

// One triangle as the shader needs it: camera-frame corner a and edges, world (x, y) of a and
// edges, normal at a and its edge differences.
struct Tri {
  float ax, ay, az, e1x, e1y, e1z, e2x, e2y, e2z;
  float wx, wy, w1x, w1y, w2x, w2y;
  float nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z;
};

inline Tri load_tri(const ShadingContext& c, std::int32_t face) {
  const Eigen::Vector3i& F = c.faces[face];
  const CameraVertex& A = c.camera[F[0]];
  const CameraVertex& B = c.camera[F[1]];
  const CameraVertex& C = c.camera[F[2]];
  const Eigen::Vector3f& WA = c.world[F[0]];
  const Eigen::Vector3f& WB = c.world[F[1]];
  const Eigen::Vector3f& WC = c.world[F[2]];
  const Eigen::Vector3f& NA = c.normals[F[0]];
  const Eigen::Vector3f& NB = c.normals[F[1]];
  const Eigen::Vector3f& NC = c.normals[F[2]];
  return {A.x, A.y, A.z, B.x - A.x, B.y - A.y, B.z - A.z, C.x - A.x, C.y - A.y, C.z - A.z,
          WA.x(), WA.y(), WB.x() - WA.x(), WB.y() - WA.y(), WC.x() - WA.x(), WC.y() - WA.y(),
          NA.x(), NA.y(), NA.z(), NB.x() - NA.x(), NB.y() - NA.y(), NB.z() - NA.z(), NC.x() - NA.x(),
          NC.y() - NA.y(), NC.z() - NA.z()};
}

// Moller-Trumbore from the camera centre along d = (dx, dy, 1): barycentrics u, v, the
// depth t (d has unit z) and how far outside the triangle the ray passes (0 inside).
inline void intersect(const Tri& T, float dx, float dy, float& u, float& v, float& t, float& miss) {
  const float px = dy * T.e2z - T.e2y, py = T.e2x - dx * T.e2z, pz = dx * T.e2y - dy * T.e2x;
  // A degenerate configuration (det = 0) yields NaNs, which every caller treats as a miss.
  const float inv = 1.0f / (T.e1x * px + T.e1y * py + T.e1z * pz);
  const float sx = -T.ax, sy = -T.ay, sz = -T.az;
  u = (sx * px + sy * py + sz * pz) * inv;
  const float qx = sy * T.e1z - sz * T.e1y, qy = sz * T.e1x - sx * T.e1z, qz = sx * T.e1y - sy * T.e1x;
  v = (dx * qx + dy * qy + qz) * inv;
  t = (T.e2x * qx + T.e2y * qy + T.e2z * qz) * inv;
  miss = max_f(max_f(-u, -v), max_f(u + v - 1.0f, 0.0f));
}

// Where the texture is looked up and what the lighting needs.
struct SurfacePoint {
  float x, y, level;  // world (x, y), mip level
  float nx, ny, nz;   // unit interpolated normal (world)
  float lx, ly, lz;   // unit vector to the camera and light (world)
  float cos0, gain;   // n . l and exposure / r^2
};

inline SurfacePoint surface(const ShadingContext& c, const Tri& T, float u, float v, float t, float dx, float dy,
                            float footprint) {
  SurfacePoint s;
  s.x = T.wx + u * T.w1x + v * T.w2x;
  s.y = T.wy + u * T.w1y + v * T.w2y;
  float nx = T.nx + u * T.n1x + v * T.n2x, ny = T.ny + u * T.n1y + v * T.n2y, nz = T.nz + u * T.n1z + v * T.n2z;
  const float in = 1.0f / std::sqrt(nx * nx + ny * ny + nz * nz);
  s.nx = nx * in;
  s.ny = ny * in;
  s.nz = nz * in;
  const float d2 = dx * dx + dy * dy + 1.0f;
  const float inv_dlen = 1.0f / std::sqrt(d2);
  const Eigen::Matrix3f& R = c.R;
  s.lx = -(R(0, 0) * dx + R(0, 1) * dy + R(0, 2)) * inv_dlen;
  s.ly = -(R(1, 0) * dx + R(1, 1) * dy + R(1, 2)) * inv_dlen;
  s.lz = -(R(2, 0) * dx + R(2, 1) * dy + R(2, 2)) * inv_dlen;
  const float cos_raw = s.nx * s.lx + s.ny * s.ly + s.nz * s.lz;
  s.cos0 = max_f(cos_raw, 0.0f);
  const float dist = t * d2 * inv_dlen;
  // Mip level from the ray's footprint, widened by foreshortening and narrowed by the (x, y)
  // parametrisation's stretch on steep walls.
  s.level = fast_log2(dist * footprint) +
            0.5f * (fast_log2(max_f(s.nz, 0.05f)) - fast_log2(max_f(cos_raw, 0.1f))) + c.inv_texel_log2;
  s.gain = c.exposure / (dist * dist);
  return s;
}

// Lambert on the mean of the smooth and the micro-relief normal (the relief should not
// flatten the shading), Blinn-Phong on the relief normal, ambient on top.
inline float light(const SurfacePoint& s, const TextureSample& tex, float* rgb) {
  const float bx = s.nx - tex.gx, by = s.ny - tex.gy, bz = s.nz;
  const float c = max_f(bx * s.lx + by * s.ly + bz * s.lz, 0.0f) / std::sqrt(bx * bx + by * by + bz * bz);
  const float c2 = c * c, c4 = c2 * c2, c8 = c4 * c4, c16 = c8 * c8, c32 = c16 * c16;
  const float c64 = c32 * c32, c128 = c64 * c64, c256 = c128 * c128, c512 = c256 * c256, c1024 = c512 * c512;
  const float spec = s.gain * tex.specular * (kSpecSharp * c1024 + kSpecBroad * c32);
  const float diffuse = s.gain * (0.5f * (s.cos0 + c)) + kAmbient;
  rgb[0] = tex.rgb[0] * diffuse + spec;
  rgb[1] = tex.rgb[1] * diffuse + spec;
  rgb[2] = tex.rgb[2] * diffuse + spec;
  return spec;
}

}  // namespace

float shade_ray(const ShadingContext& ctx, float dx, float dy, const std::int32_t* faces, int n_faces, float footprint,
                float* rgb) {
  rgb[0] = rgb[1] = rgb[2] = 0.0f;
  Tri best{};
  float bu = 0, bv = 0, bt = 0, best_miss = std::numeric_limits<float>::infinity();
  bool found = false;
  for (int k = 0; k < n_faces; ++k) {
    if (faces[k] < 0 || (k > 0 && faces[k] == faces[k - 1])) continue;
    const Tri T = load_tri(ctx, faces[k]);
    float u, v, t, miss;
    intersect(T, dx, dy, u, v, t, miss);
    if (miss < best_miss && t > 0.0f) {
      best_miss = miss;
      best = T;
      bu = u;
      bv = v;
      bt = t;
      found = true;
      if (miss <= kMissTolerance) break;
    }
  }
  if (!found) return 0.0f;
  if (best_miss > kMissTolerance) {  // stay on the nearest candidate
    bu = clamp_f(bu, 0.0f, 1.0f);
    bv = clamp_f(bv, 0.0f, 1.0f - bu);
  }
  const SurfacePoint s = surface(ctx, best, bu, bv, bt, dx, dy, footprint);
  TextureSample tex;
  ctx.texture->lookup(s.x, s.y, s.level, tex);
  return light(s, tex, rgb);
}

void BatchShader::add(float dx, float dy, std::int32_t face, int tag) {
  if (n_ == dx_.size()) {
    const std::size_t cap = std::max<std::size_t>(64, 2 * n_);
    dx_.resize(cap);
    dy_.resize(cap);
    face_.resize(cap);
    tag_.resize(cap);
  }
  dx_[n_] = dx;
  dy_[n_] = dy;
  face_[n_] = face;
  tag_[n_] = tag;
  ++n_;
}

void BatchShader::shade(const ShadingContext& ctx, float footprint) {
  rgb_.resize(3 * n_);
  spec_.resize(n_);
  missed_.resize(n_);
  // Structure-of-arrays scratch for one chunk: the gathers (triangle data, texels) are
  // scalar, the arithmetic between them runs over plain arrays and vectorises.
  struct TriArrays {
    float ax[kChunk], ay[kChunk], az[kChunk], e1x[kChunk], e1y[kChunk], e1z[kChunk], e2x[kChunk], e2y[kChunk], e2z[kChunk], wx[kChunk], wy[kChunk], w1x[kChunk], w1y[kChunk], w2x[kChunk], w2y[kChunk], nx[kChunk], ny[kChunk], nz[kChunk], n1x[kChunk], n1y[kChunk], n1z[kChunk], n2x[kChunk], n2y[kChunk], n2z[kChunk];
  };
  struct PointArrays {
    float x[kChunk], y[kChunk], level[kChunk], nx[kChunk], ny[kChunk], nz[kChunk], lx[kChunk], ly[kChunk], lz[kChunk], cos0[kChunk], gain[kChunk];
  };
  TriArrays A;
  PointArrays P;
  float tex[6][kChunk];
  float miss[kChunk], depth[kChunk], r[3][kChunk], sp[kChunk];
  for (std::size_t base = 0; base < n_; base += kChunk) {
    const int m = static_cast<int>(std::min<std::size_t>(kChunk, n_ - base));
    const float* dx = &dx_[base];
    const float* dy = &dy_[base];
    for (int k = 0; k < m; ++k) {
      // No face (a supersample of a silhouette pixel over the background): an all-zero
      // triangle, whose NaN barycentrics mark the ray as missed.
      const std::int32_t f = face_[base + static_cast<std::size_t>(k)];
      const Tri T = f >= 0 ? load_tri(ctx, f) : Tri{};
      A.ax[k] = T.ax;
      A.ay[k] = T.ay;
      A.az[k] = T.az;
      A.e1x[k] = T.e1x;
      A.e1y[k] = T.e1y;
      A.e1z[k] = T.e1z;
      A.e2x[k] = T.e2x;
      A.e2y[k] = T.e2y;
      A.e2z[k] = T.e2z;
      A.wx[k] = T.wx;
      A.wy[k] = T.wy;
      A.w1x[k] = T.w1x;
      A.w1y[k] = T.w1y;
      A.w2x[k] = T.w2x;
      A.w2y[k] = T.w2y;
      A.nx[k] = T.nx;
      A.ny[k] = T.ny;
      A.nz[k] = T.nz;
      A.n1x[k] = T.n1x;
      A.n1y[k] = T.n1y;
      A.n1z[k] = T.n1z;
      A.n2x[k] = T.n2x;
      A.n2y[k] = T.n2y;
      A.n2z[k] = T.n2z;
    }
    for (int k = 0; k < m; ++k) {
      const Tri T{A.ax[k], A.ay[k], A.az[k], A.e1x[k], A.e1y[k], A.e1z[k], A.e2x[k], A.e2y[k], A.e2z[k], A.wx[k], A.wy[k], A.w1x[k], A.w1y[k], A.w2x[k], A.w2y[k], A.nx[k], A.ny[k], A.nz[k], A.n1x[k], A.n1y[k], A.n1z[k], A.n2x[k], A.n2y[k], A.n2z[k]};
      float u, v;
      intersect(T, dx[k], dy[k], u, v, depth[k], miss[k]);
      const SurfacePoint s = surface(ctx, T, u, v, depth[k], dx[k], dy[k], footprint);
      P.x[k] = s.x;
      P.y[k] = s.y;
      P.level[k] = s.level;
      P.nx[k] = s.nx;
      P.ny[k] = s.ny;
      P.nz[k] = s.nz;
      P.lx[k] = s.lx;
      P.ly[k] = s.ly;
      P.lz[k] = s.lz;
      P.cos0[k] = s.cos0;
      P.gain[k] = s.gain;
    }
    for (int k = 0; k < m; ++k) {
      TextureSample t;
      ctx.texture->lookup(P.x[k], P.y[k], P.level[k], t);
      tex[0][k] = t.rgb[0];
      tex[1][k] = t.rgb[1];
      tex[2][k] = t.rgb[2];
      tex[3][k] = t.specular;
      tex[4][k] = t.gx;
      tex[5][k] = t.gy;
    }
    for (int k = 0; k < m; ++k) {
      const SurfacePoint s{P.x[k], P.y[k], P.level[k], P.nx[k], P.ny[k], P.nz[k], P.lx[k], P.ly[k], P.lz[k], P.cos0[k], P.gain[k]};
      const TextureSample t{{tex[0][k], tex[1][k], tex[2][k]}, tex[3][k], tex[4][k], tex[5][k]};
      float rgb[3];
      sp[k] = light(s, t, rgb);
      r[0][k] = rgb[0];
      r[1][k] = rgb[1];
      r[2][k] = rgb[2];
    }
    for (int k = 0; k < m; ++k) {
      const std::size_t i = base + static_cast<std::size_t>(k);
      spec_[i] = sp[k];
      rgb_[3 * i] = r[0][k];
      rgb_[3 * i + 1] = r[1][k];
      rgb_[3 * i + 2] = r[2][k];
      missed_[i] = (!(miss[k] <= kMissTolerance) || !(depth[k] > 0.0f)) ? 1 : 0;
    }
  }
}

}  // namespace qdslam::synth
