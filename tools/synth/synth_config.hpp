// Settings of one qdslam-synth run (the command line maps onto these one to one).
#pragma once

#include <cstdint>
#include <string>

#include "tools/synth/camera_model.hpp"

namespace qdslam::synth {

struct SynthConfig {
  std::string output;            // directory to write
  int width = 640;               // pixels, [64, 1920]
  int height = 480;              // pixels, [64, 1080]
  int frames = 300;              // the sweep spans all of them
  std::uint64_t seed = 1;        // scene, texture, trajectory wiggles and noise
  double fps = 30.0;             // timestamps are i / fps
  bool depth = false;            // also write 16-bit depth PNGs (0.01 mm units)
  double noise = 1.5;            // Gaussian sensor noise sigma, 8-bit levels
  bool motion_blur = false;      // average sub-frames over the open shutter
  int blur_samples = 5;          // sub-frames per frame with --motion-blur
  double shutter = 0.5;          // open fraction of the frame interval
  bool vignetting = true;
  bool circular_fov = false;
  Distortion distortion{0, 0, 0, 0, 0};  // k1 k2 p1 p2 k3 (OpenCV)
  double hfov_deg = 70.0;        // horizontal field of view of the pinhole part
  int supersample = 2;           // anti-aliasing samples per pixel along each axis
  double mesh_spacing = 0.5;     // ground-truth grid spacing, mm
  double texel = 0.1;            // finest texture texel, mm
  int png_compression = -1;      // zlib level 0-9 of the PNGs; -1 = OpenCV's fast default (SUB filter, level 1)
  std::string command_line;      // recorded in README.txt

  // Throws ConfigError naming the option, the value and the allowed range.
  void validate() const;
};

}  // namespace qdslam::synth
