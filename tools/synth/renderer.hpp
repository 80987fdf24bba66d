// CPU renderer of the synthetic laparoscope image: visibility-buffer rasterisation, then per
// sample an exact ray/triangle intersection, perspective-correct normal and texture, and
// shading by a point light at the camera tip (inverse-square diffuse, wet Blinn-Phong
// highlights that move with the camera, a little ambient). Supersampled, optionally motion
// blurred, then the sensor: vignetting, circular scope mask, tone curve, sRGB, Gaussian noise.
// Lens distortion is rendered exactly: every sample's ray is the calibration's undistortion
// of its pixel position. The clinical effects (renderer_effects.cpp) hook in per exposure:
// the breathing wall deforms the rasterised mesh, glints and instruments are added to the
// radiance, and smoke and auto-exposure gain act in the sensor.
#pragma once

#include <opencv2/core.hpp>
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "tools/synth/glints.hpp"
#include "tools/synth/instruments.hpp"
#include "tools/synth/noise.hpp"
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

// The scene at one exposure instant, beyond the camera pose.
struct SceneState {
  float breathing_mm = 0.0f;            // amount of the deformation set by set_breathing()
  std::vector<Instrument> instruments;  // world frame
};

// Sensor conditions of one frame.
struct SensorState {
  float gain = 1.0f;   // auto-exposure gain on the radiance
  float smoke = 0.0f;  // strength of the smoke veil, [0, 1)
  float smoke_fill = 0.0f;  // how much of the gaps between billows dense smoke fills, [0, 1]
  double time = 0.0;   // seconds, animates the smoke's pattern
};

// Large class: the image formation of the synthetic laparoscope — rasterised geometry, tissue
// texture, the light at the tip with specular glints, instruments, smoke, motion blur, the sensor's
// gain, noise and compression — shares per-frame buffers and one random stream keyed by the frame,
// which is what makes a frame reproducible. The geometry is Rasterizer's, the texture TissueTexture's.
class Renderer {
 public:
  // Throws ConfigError if the options are out of range or the distortion cannot be inverted
  // over the image.
  Renderer(const Scene& scene, const TissueTexture& texture, const CameraIntrinsics& k, const RenderOptions& options);

  // 8-bit BGR image. With several poses (motion blur), their radiance is averaged before the
  // sensor response. The noise depends only on (options.seed, frame_index).
  cv::Mat render(std::span<const SE3d> poses, std::uint64_t frame_index);
  cv::Mat render(const SE3d& T_w_c, std::uint64_t frame_index) { return render(std::span<const SE3d>(&T_w_c, 1), frame_index); }
  // With the clinical effects: states[k] (if not empty) is the scene at poses[k]. When
  // instrument_mask is not null it receives a CV_8U image, 255 where an instrument covers
  // any part of the pixel at the last pose (the frame time).
  cv::Mat render(std::span<const SE3d> poses, std::span<const SceneState> states, const SensorState& sensor,
                 std::uint64_t frame_index, cv::Mat* instrument_mask);

  // Glints drawn on top of the tissue (null: none). The field must outlive the renderer.
  void set_glints(const GlintField* glints) { glints_ = glints; }
  // Per-vertex displacement of the breathing wall per mm of SceneState::breathing_mm.
  void set_breathing(std::vector<Eigen::Vector3f> direction) { rasterizer_.set_deformation(std::move(direction)); }

  // Camera-frame z (mm) of the surface at rest (no breathing, no instruments) through each
  // pixel centre, 0 where there is none (CV_32F).
  cv::Mat depth(const SE3d& T_w_c);

  // views[v] += 1 for every mesh vertex (at rest) seen from T_w_c: inside the image, facing
  // the camera, not occluded, and not on a pixel marked in `occluded` (an instrument mask).
  void add_views(const SE3d& T_w_c, std::vector<std::uint32_t>& views, const cv::Mat* occluded = nullptr);

  const RasterCamera& raster_camera() const { return raster_; }
  const CameraIntrinsics& intrinsics() const { return k_; }

  // The exposure that makes tissue at the sweep's median viewing distance well exposed
  // (a fixed auto-exposure: constant over the sequence, so brightness follows 1/r^2).
  static double auto_exposure(const Scene& scene, const Trajectory& poses);

 private:
  ShadingContext shading_context(const SE3d& T_w_c) const;
  void rasterize(const SE3d& T_w_c, float breathing_mm = 0.0f);
  void accumulate_radiance(const SE3d& T_w_c, float breathing_mm, std::vector<float>& accum);
  // renderer_effects.cpp: glints and instruments on one exposure's radiance, the smoke veil.
  void add_glints(const SE3d& T_w_c, float breathing_mm, std::vector<float>& accum) const;
  void composite_instruments(const SE3d& T_w_c, const std::vector<Instrument>& instruments, std::vector<float>& accum,
                             cv::Mat* mask) const;
  float smoke_density(int x, int y, double time) const;
  void sample_ray(int x, int y, int a, int b, float& dx, float& dy) const;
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

  std::vector<float> accum_;       // linear radiance of the frame being rendered
  std::vector<float> pose_accum_;  // of one exposure of it, with the clinical effects
  const GlintField* glints_ = nullptr;
  GradientNoise3 smoke_noise_;
  Rasterizer rasterizer_;
  VisibilityBuffer vis_;
  SE3d vis_pose_;
  float vis_breathing_ = 0.0f;
  bool vis_valid_ = false;
};

}  // namespace qdslam::synth
