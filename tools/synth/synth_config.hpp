// Settings of one qdslam-synth run (the command line maps onto these one to one).
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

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

  // Clinical realism (issue 17). Every effect is off by default, so that the default sequence
  // stays byte for byte what it was; --clinical turns them all on (apply_clinical_preset).
  bool clinical = false;             // recorded in README.txt; masks/ is written with it
  std::string compression = "none";  // none | jpeg | h264 | auto (h264 if OpenCV's FFmpeg can encode it, else jpeg);
                                     // h264 output is not byte-reproducible (see apply_clinical_preset)
  int jpeg_quality = 0;              // [1, 100]; 0 = seeded in [70, 85]
  bool miscalibrate = false;         // also write calibration_given.yaml: focal 2-4 %, pp <= 5 px, k1 unmodelled
  double sparkles = 0.0;             // wet glint sites per cm^2 of tissue, [0, 400]; 0 = none
  int instruments = 0;               // surgical instruments, [0, 3]
  bool smoke = false;                // smoke / haze episodes
  bool exposure_changes = false;     // auto-exposure-like gain steps and ramps
  bool breathing = false;            // the abdominal wall moves ~2 mm at 0.2-0.3 Hz, organs rigid

  // Procedure events (events.hpp): the names, each at most once, in event_names() order; empty =
  // none, and then nothing in the output changes.
  std::vector<std::string> events;
  // Length of the blackout event: 1 s is the scope pulled out and put back at the same place; a
  // few seconds on a long sweep bring it back elsewhere (a new map, merged on a later revisit).
  double blackout_seconds = 1.0;  // [0.1, 60] s
  // The long sweep: a figure of eight over the cavity, one crossing per pass_seconds, for as many
  // frames as asked, instead of one crossing spread over all of them.
  bool long_sweep = false;
  double pass_seconds = 10.0;  // [2, 600] s
  // > 0: the camera retraces the sweep's first retrace_seconds forward and back, over the same
  // path, for all the frames (a map that stops growing once the path is mapped). [1, 600] s,
  // shorter than the sequence.
  double retrace_seconds = 0.0;

  // The sequence's length: from the first frame's time to the last's (at least one frame period).
  double duration_s() const { return std::max(frames - 1, 1) / fps; }

  bool has_event(const std::string& name) const {
    return std::find(events.begin(), events.end(), name) != events.end();
  }
  // masks/ is written with --clinical, whenever there are instruments and with the occlusion event.
  bool writes_masks() const { return clinical || instruments > 0 || has_event("occlusion"); }
  bool any_clinical_effect() const {
    return compression != "none" || miscalibrate || sparkles > 0.0 || instruments > 0 || smoke || exposure_changes ||
           breathing;
  }

  // Throws ConfigError naming the option, the value and the allowed range.
  void validate() const;
};

// What --clinical turns on: every effect above at its clinical setting (JPEG compression,
// miscalibration, 120 glint sites per cm^2, two instruments, smoke, exposure changes, breathing).
void apply_clinical_preset(SynthConfig& config);

}  // namespace qdslam::synth
