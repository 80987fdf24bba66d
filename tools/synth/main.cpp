// qdslam-synth: generates a synthetic laparoscopy sequence with exact ground truth (poses,
// calibration, surface mesh with visibility counts, optional depth).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iostream>
#include <sstream>
#include <string>

#include "core/base/error.hpp"
#include "tools/synth/events.hpp"
#include "tools/synth/sequence.hpp"

namespace {

qdslam::synth::Distortion parse_distortion(const std::string& text) {
  qdslam::synth::Distortion d{0, 0, 0, 0, 0};
  std::stringstream ss(text);
  std::string item;
  std::size_t n = 0;
  while (std::getline(ss, item, ',')) {
    if (n >= d.size()) break;
    std::size_t used = 0;
    try {
      d[n] = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    while (used < item.size() && std::isspace(static_cast<unsigned char>(item[used]))) ++used;
    if (item.empty() || used != item.size()) {
      throw qdslam::ConfigError("--distortion '" + text + "': '" + item + "' is not a number");
    }
    ++n;
  }
  if ((n != 4 && n != 5) || std::getline(ss, item, ',')) {
    throw qdslam::ConfigError("--distortion '" + text + "': expected 4 or 5 comma-separated numbers k1,k2,p1,p2[,k3]");
  }
  return d;
}

}  // namespace

int main(int argc, char** argv) {
  qdslam::synth::SynthConfig c;
  std::string distortion;
  CLI::App app{"qdslam-synth: synthetic laparoscopy sequence with exact ground truth (poses, calibration,\n"
               "surface mesh with per-vertex visibility, optional depth). Units: millimetres."};
  app.add_option("--output,-o", c.output, "Output directory (created if missing)")->required();
  app.add_option("--width", c.width, "Image width in pixels [64, 1920]")->capture_default_str();
  app.add_option("--height", c.height, "Image height in pixels [64, 1080]")->capture_default_str();
  auto* o_frames =
      app.add_option("--frames", c.frames, "Number of frames; the sweep spans all of them (see --long-sweep)")
          ->capture_default_str();
  double duration_s = 0.0;
  app.add_option("--duration", duration_s, "Length in seconds instead of --frames: frames = round(SECONDS x fps)")
      ->excludes(o_frames);
  app.add_option("--seed", c.seed, "Seed of the scene, texture, trajectory wiggles and noise")->capture_default_str();
  app.add_option("--fps", c.fps, "Frame rate; frame i is at t = i / fps")->capture_default_str();
  app.add_flag("--depth", c.depth, "Also write depth/*.png: 16-bit z in units of 0.01 mm, 0 = no surface");
  app.add_option("--noise", c.noise, "Gaussian sensor noise sigma in 8-bit grey levels")->capture_default_str();
  app.add_flag("--motion-blur", c.motion_blur, "Average sub-frames along the trajectory over the open shutter");
  app.add_option("--blur-samples", c.blur_samples, "Sub-frames per frame with --motion-blur")->capture_default_str();
  app.add_option("--shutter", c.shutter, "Open fraction of the frame interval with --motion-blur")->capture_default_str();
  app.add_flag("--vignetting,!--no-vignetting", c.vignetting, "Radial fall-off of lens and light (default on)");
  app.add_flag("--circular-fov", c.circular_fov, "Circular endoscope field stop, black outside");
  app.add_option("--distortion", distortion, "Lens distortion k1,k2,p1,p2[,k3] (OpenCV), rendered exactly");
  app.add_option("--hfov", c.hfov_deg, "Horizontal field of view in degrees")->capture_default_str();
  app.add_option("--supersample", c.supersample, "Anti-aliasing samples per pixel along each axis [1, 4]")
      ->capture_default_str();
  app.add_option("--mesh-spacing", c.mesh_spacing, "Ground-truth mesh grid spacing in mm")->capture_default_str();
  app.add_option("--texel", c.texel, "Finest texture texel in mm")->capture_default_str();
  app.add_option("--png-compression", c.png_compression, "zlib level of the PNGs [0, 9]; -1 = fast default")->capture_default_str();
  bool clinical = false;
  app.add_flag("--clinical", clinical,
               "Clinical realism preset: turns on every effect below (--compression jpeg --miscalibrate "
               "--sparkles 120 --instruments 2 --smoke --exposure-changes --breathing); an effect given "
               "explicitly overrides the preset, e.g. --clinical --no-smoke");
  auto* o_compression = app.add_option("--compression", c.compression,
                                       "Lossy compression of the frames: none, jpeg, h264 (OpenCV's FFmpeg backend; not byte-reproducible) "
                                       "or auto (h264 if it can be encoded here, else jpeg); the PNGs hold the decoded frames")
                            ->capture_default_str();
  auto* o_quality = app.add_option("--jpeg-quality", c.jpeg_quality, "JPEG quality [1, 100]; 0 = seeded in [70, 85]")
                        ->capture_default_str();
  auto* o_miscal = app.add_flag("--miscalibrate,!--no-miscalibrate", c.miscalibrate,
                                "Render with a barrel k1 (unless --distortion sets one) and also write "
                                "calibration_given.yaml: focal 2-4 % off, principal point up to 5 px off, k1 left out");
  auto* o_sparkles = app.add_option("--sparkles", c.sparkles,
                                    "Wet-tissue glints: sites per cm^2 [0, 400] (0 = none); hundreds of tiny "
                                    "view-dependent sparkles per frame at 120")
                         ->capture_default_str();
  auto* o_instruments = app.add_option("--instruments", c.instruments,
                                       "Surgical graspers entering the view [0, 3]; masks/*.png marks their pixels")
                            ->capture_default_str();
  auto* o_smoke = app.add_flag("--smoke,!--no-smoke", c.smoke, "Smoke / haze episodes");
  auto* o_exposure = app.add_flag("--exposure-changes,!--no-exposure-changes", c.exposure_changes,
                                  "Auto-exposure-like gain steps and ramps");
  auto* o_breathing = app.add_flag("--breathing,!--no-breathing", c.breathing,
                                   "The abdominal wall moves ~2 mm at 0.2-0.3 Hz; organs rigid; ground truth at rest");
  std::string events;
  app.add_option("--events", events,
                 "Procedure events, comma-separated, or 'all'; each placed from the seed inside the sweep and listed "
                 "in events.txt (kind, first frame, last frame, parameter) and README.txt:\n"
                 "  blackout:  1 s (--blackout-seconds) of nearly black frames, the scope pulled out (poses go on)\n"
                 "  occlusion: 2 s of a thick grey instrument right in front of the lens covering 40 % of the view, "
                 "moving slightly; marked in masks/ (which it turns on)\n"
                 "  smoke:     a 3 s dense smoke episode\n"
                 "  swing:     a 0.5 s swing of the scope about its trocar by 10-14 deg and back, motion blurred\n"
                 "  loop:      the last 15 % of the frames (at most 5 s) return smoothly to the first frame's pose\n"
                 "Events in [5 %, 85 %] of the sweep shrink in proportion when the sequence is shorter than 10 s; "
                 "at least 30 frames");
  app.add_option("--blackout-seconds", c.blackout_seconds,
                 "Length of the blackout event in seconds [0.1, 60]; with --long-sweep a few seconds bring the "
                 "scope back at another place of the cavity")
      ->capture_default_str();
  app.add_flag("--long-sweep", c.long_sweep,
               "Figure of eight over the cavity, one crossing per --pass-seconds, back and forth for all the frames "
               "(revisits the tissue; e.g. --duration 300 for 5 minutes); default: one crossing over all frames");
  app.add_option("--pass-seconds", c.pass_seconds, "Seconds per crossing of the cavity with --long-sweep [2, 600]")
      ->capture_default_str();
  app.add_option("--retrace", c.retrace_seconds,
                 "The camera goes over the sweep's first SECONDS forward and back, on the same path, for all the "
                 "frames (a map that stops growing once the path is mapped; memory tests) [1, 600], shorter than the "
                 "sequence; default 0: off");
  CLI11_PARSE(app, argc, argv);
  if (clinical) {
    qdslam::synth::SynthConfig preset = c;
    qdslam::synth::apply_clinical_preset(preset);
    c.clinical = true;
    if (o_compression->count() == 0) c.compression = preset.compression;
    if (o_miscal->count() == 0) c.miscalibrate = preset.miscalibrate;
    if (o_sparkles->count() == 0) c.sparkles = preset.sparkles;
    if (o_instruments->count() == 0) c.instruments = preset.instruments;
    if (o_smoke->count() == 0) c.smoke = preset.smoke;
    if (o_exposure->count() == 0) c.exposure_changes = preset.exposure_changes;
    if (o_breathing->count() == 0) c.breathing = preset.breathing;
  }
  if (app.count("--pass-seconds") > 0 && !c.long_sweep) {
    std::cerr << "qdslam-synth: error: --pass-seconds needs --long-sweep\n";
    return 1;
  }
  if (o_quality->count() > 0 && c.compression != "jpeg" && c.compression != "auto") {
    std::cerr << "qdslam-synth: error: --jpeg-quality needs --compression jpeg (or auto), not '" << c.compression << "'\n";
    return 1;
  }

  for (int i = 0; i < argc; ++i) c.command_line += (i ? " " : "") + std::string(argv[i]);
  try {
    if (!distortion.empty()) c.distortion = parse_distortion(distortion);
    if (app.count("--events") > 0) c.events = qdslam::synth::parse_event_list(events);
    if (app.count("--duration") > 0) {
      if (!(duration_s > 0.0 && duration_s * c.fps <= 100000.0)) {
        throw qdslam::ConfigError("--duration " + std::to_string(duration_s) + " s is out of the allowed range (0, " +
                                  std::to_string(100000.0 / c.fps) + "] at " + std::to_string(c.fps) + " fps");
      }
      c.frames = std::max(1, static_cast<int>(std::lround(duration_s * c.fps)));
    }
    qdslam::synth::generate_sequence(c, &std::cerr);
  } catch (const qdslam::Error& e) {
    std::cerr << "qdslam-synth: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "qdslam-synth: unexpected error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
