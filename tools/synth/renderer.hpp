// CPU renderer of the synthetic laparoscope image: visibility-buffer rasterisation, then per
// sample an exact ray/triangle intersection, perspective-correct normal and texture, and
// shading by a point light at the camera tip (inverse-square diffuse, wet Blinn-Phong
// highlights that move with the camera, a little ambient). Supersampled, optionally motion
// blurred, then the sensor: vignetting, circular scope mask, tone curve, sRGB, Gaussian noise.
// Lens distortion is rendered exactly: every sample's ray is the calibration's undistortion
// of its pixel position.
#pragma once

#include <opencv2/core.hpp>
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "tools/synth/rasterizer.hpp"
#include "tools/synth/scene.hpp"
#include "tools/synth/shading.hpp"
#include "tools/synth/texture.hpp"

namespace qdslam::synth {

struct RenderOptions {
  int supersample = 2;        // samples per pixel along each axis (1..4), used adaptively on
                              // silhouettes and highlights; elsewhere one ray and the pixel-sized mip
  bool vignetting = true;     // radial fall-off of lens and light cone
  bool circular_fov = false;  // black outside the scope's circular field stop
  double noise_sigma = 1.5;   // Gaussian sensor noise, 8-bit grey levels
  double exposure = 1.0;      // radiance = exposure * (...) / r^2; see auto_exposure()
  std::uint64_t seed = 1;     // sensor-noise stream
};

class Renderer {
 public:
  // Throws ConfigError if the options are out of range or the distortion cannot be inverted
  // over the image.
  Renderer(const Scene& scene, const TissueTexture& texture, const CameraIntrinsics& k, const RenderOptions& options);

  // 8-bit BGR image. With several poses (motion blur), their radiance is averaged before the
  // sensor response. The noise depends only on (options.seed, frame_index).
  cv::Mat render(std::span<const SE3d> poses, std::uint64_t frame_index);
  cv::Mat render(const SE3d& T_w_c, std::uint64_t frame_index) { return render(std::span<const SE3d>(&T_w_c, 1), frame_index); }

  // Camera-frame z (mm) of the surface through each pixel centre, 0 where there is none (CV_32F).
  cv::Mat depth(const SE3d& T_w_c);

  // views[v] += 1 for every mesh vertex seen from T_w_c: inside the image, facing the camera
  // and not occluded.
  void add_views(const SE3d& T_w_c, std::vector<std::uint32_t>& views);

  const RasterCamera& raster_camera() const { return raster_; }
  const CameraIntrinsics& intrinsics() const { return k_; }

  // The exposure that makes tissue at the sweep's median viewing distance well exposed
  // (a fixed auto-exposure: constant over the sequence, so brightness follows 1/r^2).
  static double auto_exposure(const Scene& scene, const Trajectory& poses);

 private:
  ShadingContext shading_context(const SE3d& T_w_c) const;
  void rasterize(const SE3d& T_w_c);
  void accumulate_radiance(const SE3d& T_w_c, std::vector<float>& accum);
  std::optional<float> exact_depth(float dx, float dy, int rx, int ry) const;

  const Scene* scene_;
  const TissueTexture* texture_;
  CameraIntrinsics k_;
  RenderOptions options_;
  RasterCamera raster_;
  bool distorted_ = false;
  // With distortion: the undistorted normalised ray (x, y) of every supersample and of every
  // pixel centre, and the raster cell nearest to each pixel centre's ray.
  std::vector<float> sample_ray_;
  std::vector<float> centre_ray_;
  std::vector<std::array<int, 2>> centre_raster_;
  std::vector<float> vignette_;   // per pixel gain (vignetting x scope mask)
  std::vector<float> tone_lut_;   // linear radiance -> 8-bit scale, tone curve and sRGB
  float tone_lut_scale_ = 1.0f;

  std::vector<float> accum_;  // linear radiance of the frame being rendered
  Rasterizer rasterizer_;
  VisibilityBuffer vis_;
  SE3d vis_pose_;
  bool vis_valid_ = false;
};

}  // namespace qdslam::synth
