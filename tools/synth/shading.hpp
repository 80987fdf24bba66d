// Surface shading of the synthetic laparoscope: a point light at the camera tip, so the
// diffuse term is albedo * cos / r^2 and the Blinn-Phong half vector is the view vector
// (wet highlights sit where the surface faces the camera and move with it), plus ambient.
// A scalar path for single rays (supersamples, edge cases) and a batched path that shades a
// row's rays in structure-of-arrays passes the compiler vectorises; both compute the same
// arithmetic, so results do not depend on the path.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "tools/synth/rasterizer.hpp"
#include "tools/synth/texture.hpp"

namespace qdslam::synth {

// Everything the shader reads for one frame.
struct ShadingContext {
  Eigen::Matrix3f R = Eigen::Matrix3f::Identity();  // R_w_c
  float inv_texel_log2 = 0.0f;                       // -log2(finest texel, mm)
  float exposure = 1.0f;                             // radiance = exposure * ... / r^2
  const Eigen::Vector3i* faces = nullptr;
  const CameraVertex* camera = nullptr;              // this frame's camera-frame vertices
  const Eigen::Vector3f* world = nullptr;
  const Eigen::Vector3f* normals = nullptr;
  const TissueTexture* texture = nullptr;
};

// Radiance of the ray (dx, dy, 1) (camera frame) on whichever candidate face it passes
// through, else on the one it misses by the least (clamped onto it). `footprint` is the ray
// spacing in mm per mm of distance, for the mip level. Returns the specular part.
float shade_ray(const ShadingContext& ctx, float dx, float dy, const std::int32_t* faces, int n_faces,
                float footprint, float* rgb);

// Rays each shaded on one given face (or -1). Rays that miss their face (a sample across a
// silhouette, a distorted ray next to its raster cell, no face) are reported so the caller can
// re-shade them with more candidates.
class BatchShader {
 public:
  void clear() { n_ = 0; }
  void add(float dx, float dy, std::int32_t face, int tag);
  std::size_t size() const { return n_; }
  void shade(const ShadingContext& ctx, float footprint);

  int tag(std::size_t k) const { return tag_[k]; }
  const float* rgb(std::size_t k) const { return &rgb_[3 * k]; }
  float specular(std::size_t k) const { return spec_[k]; }
  bool missed(std::size_t k) const { return missed_[k] != 0; }

 private:
  std::size_t n_ = 0;
  std::vector<float> dx_, dy_, rgb_, spec_;
  std::vector<std::int32_t> face_;
  std::vector<int> tag_;
  std::vector<std::uint8_t> missed_;
};

}  // namespace qdslam::synth
