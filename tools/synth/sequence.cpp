// Generation of a complete sequence, and validation of its settings.
#include "tools/synth/sequence.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <sstream>

#include "core/base/error.hpp"
#include "tools/synth/clinical.hpp"
#include "tools/synth/compression.hpp"
#include "tools/synth/events.hpp"
#include "tools/synth/glints.hpp"
#include "tools/synth/renderer.hpp"
#include "tools/synth/scene.hpp"
#include "tools/synth/texture.hpp"
#include "tools/synth/trajectory.hpp"
#include "tools/synth/writer.hpp"

namespace qdslam::synth {
namespace {

template <class T>
void check_range(const char* option, T value, T lo, T hi, const char* unit = "") {
  if (!(value >= lo && value <= hi)) {
    std::ostringstream o;
    o << option << " " << value << " is out of the allowed range [" << lo << ", " << hi << "]" << unit;
    throw ConfigError(o.str());
  }
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

void SynthConfig::validate() const {
  if (output.empty()) throw ConfigError("--output is required: the directory to write the sequence to");
  check_range("--width", width, 64, 1920, " pixels");
  check_range("--height", height, 64, 1080, " pixels");
  check_range("--frames", frames, 1, 100000);
  check_range("--fps", fps, 1.0, 1000.0);
  check_range("--noise", noise, 0.0, 50.0, " grey levels");
  check_range("--blur-samples", blur_samples, 2, 32);
  check_range("--shutter", shutter, 0.01, 1.0);
  check_range("--hfov", hfov_deg, 30.0, 120.0, " degrees");
  check_range("--supersample", supersample, 1, 4);
  check_range("--mesh-spacing", mesh_spacing, 0.2, 2.0, " mm");
  check_range("--texel", texel, 0.05, 1.0, " mm");
  check_range("--png-compression", png_compression, -1, 9);
  if (compression != "none" && compression != "jpeg" && compression != "h264" && compression != "auto") {
    throw ConfigError("--compression '" + compression + "' is not one of none, jpeg, h264, auto");
  }
  if (jpeg_quality != 0) check_range("--jpeg-quality", jpeg_quality, 1, 100, " (0 = seeded in [70, 85])");
  check_range("--sparkles", sparkles, 0.0, 400.0, " glint sites per cm^2");
  check_range("--instruments", instruments, 0, 3);
  check_range("--pass-seconds", pass_seconds, 2.0, 600.0, " s");
  if (retrace_seconds != 0.0) {
    check_range("--retrace", retrace_seconds, 1.0, 600.0, " s");
    if (!(retrace_seconds < duration_s()))
      throw ConfigError("--retrace " + std::to_string(retrace_seconds) + " s must be shorter than the sequence (" +
                        std::to_string(duration_s()) + " s): there would be nothing to retrace");
  }
  check_range("--blackout-seconds", blackout_seconds, 0.1, 60.0, " s");
  for (std::size_t i = 0; i < events.size(); ++i) {
    const auto& names = event_names();
    std::string allowed;
    for (const auto& n : names) allowed += (allowed.empty() ? "" : ", ") + n;
    if (std::find(names.begin(), names.end(), events[i]) == names.end()) {
      throw ConfigError("--events: '" + events[i] + "' is not one of " + allowed + ", all");
    }
    if (std::find(events.begin(), events.begin() + static_cast<std::ptrdiff_t>(i), events[i]) !=
        events.begin() + static_cast<std::ptrdiff_t>(i)) {
      throw ConfigError("--events: '" + events[i] + "' is listed twice");
    }
  }
  if (!events.empty() && frames < 30) {
    throw ConfigError("--frames " + std::to_string(frames) + " is too few for --events: give at least 30");
  }
  for (double d : distortion) {
    if (!std::isfinite(d) || std::abs(d) > 10.0) {
      throw ConfigError("--distortion coefficient " + std::to_string(d) + " is out of the allowed range [-10, 10]");
    }
  }
}

SynthSummary generate_sequence(const SynthConfig& config, std::ostream* progress) {
  config.validate();
  const auto t0 = std::chrono::steady_clock::now();
  auto say = [&](const std::string& msg) {
    if (progress) *progress << "qdslam-synth: " << msg << std::endl;
  };

  const SequenceWriter writer(config);
  SceneOptions so;
  so.seed = config.seed;
  so.spacing_mm = config.mesh_spacing;
  const Scene scene(so);
  const TissueTexture texture(scene, config.seed, config.texel);
  const double duration = config.duration_s();
  const SweepTrajectory sweep(scene, config.seed, duration, config.long_sweep ? config.pass_seconds : 0.0,
                              config.retrace_seconds);
  const ClinicalSchedule clinical(config, scene, sweep);
  const CameraIntrinsics k =
      make_intrinsics(config.width, config.height, config.hfov_deg, clinical.rendered_distortion());
  // Without events its poses are the sweep's.
  const EventSchedule events(config, sweep, k);
  const Trajectory poses = events.sample(config.frames, config.fps);

  RenderOptions ro;
  ro.supersample = config.supersample;
  ro.vignetting = config.vignetting;
  ro.circular_fov = config.circular_fov;
  ro.noise_sigma = config.noise;
  ro.seed = config.seed;
  ro.exposure = Renderer::auto_exposure(scene, poses);
  Renderer renderer(scene, texture, k, ro);
  std::optional<GlintField> glints;
  if (config.sparkles > 0.0) {
    glints.emplace(scene, texture, config.seed, config.sparkles);
    renderer.set_glints(&*glints);
  }
  if (config.breathing) {
    const auto& mesh = scene.mesh();
    std::vector<Eigen::Vector3f> dir(mesh.vertices.size());
    for (std::size_t v = 0; v < dir.size(); ++v) {
      dir[v] = static_cast<float>(scene.wall_weight(mesh.vertices[v].x(), mesh.vertices[v].y())) * mesh.normals[v];
    }
    renderer.set_breathing(std::move(dir));
  }
  std::string compression = config.compression;
  if (compression == "auto") compression = h264_encoding_available(config.output) ? "h264" : "jpeg";
  std::optional<H264RoundTrip> h264;
  if (compression == "h264") h264.emplace(writer.path(".frames_h264.mp4"), cv::Size(k.width, k.height), config.fps);
  const bool scene_states = config.breathing || config.instruments > 0 || config.has_event("occlusion");
  {
    std::ostringstream o;
    o.precision(3);
    o << "scene " << scene.mesh().vertices.size() << " vertices, texture " << texture.level_count()
      << " levels, set-up " << seconds_since(t0) << " s; rendering " << config.frames << " frames "
      << config.width << "x" << config.height << " to " << config.output;
    if (config.any_clinical_effect()) {
      o << "; clinical effects: compression " << compression << (glints ? ", " + std::to_string(glints->size()) + " glint sites" : "")
        << ", " << config.instruments << " instruments" << (config.smoke ? ", smoke" : "")
        << (config.exposure_changes ? ", exposure changes" : "") << (config.breathing ? ", breathing" : "")
        << (config.miscalibrate ? ", miscalibration" : "");
    }
    if (config.long_sweep) o << "; long sweep, a crossing every " << config.pass_seconds << " s";
    if (config.retrace_seconds > 0.0) o << "; the first " << config.retrace_seconds << " s retraced forward and back";
    for (const auto& e : events.events()) o << "; " << e.kind << " frames " << e.first << "-" << e.last;
    say(o.str());
  }

  std::vector<std::uint32_t> views(scene.mesh().vertices.size(), 0);
  std::vector<SE3d> exposure_poses;
  std::vector<SceneState> states;
  cv::Mat mask;
  const int report_every = std::max(1, config.frames / 20);
  for (int i = 0; i < config.frames; ++i) {
    const SE3d& T = poses[static_cast<std::size_t>(i)].T_w_c;
    const double t = poses[static_cast<std::size_t>(i)].timestamp;
    exposure_poses.clear();
    states.clear();
    auto add_exposure = [&](double ts, const SE3d& pose) {
      exposure_poses.push_back(pose);
      if (scene_states) {
        std::vector<Instrument> instruments = clinical.instruments(ts);
        if (auto occluder = events.occluder(i, ts, pose)) instruments.push_back(std::move(*occluder));
        states.push_back({static_cast<float>(clinical.breathing_mm(ts)), std::move(instruments)});
      }
    };
    const bool blackout = events.blackout(i);
    if (!blackout && (config.motion_blur || events.blurred(i))) {
      // Sub-frames spread over the open shutter, centred on the frame time; the centre pose
      // goes last so that depth and visibility reuse its rasterisation.
      const double open = config.shutter / config.fps;
      for (int s = 0; s < config.blur_samples; ++s) {
        const double ts = t + open * ((s + 0.5) / config.blur_samples - 0.5);
        if (std::abs(ts - t) > 1e-12) add_exposure(ts, events.pose_at(ts));
      }
    }
    add_exposure(t, T);
    SensorState sensor;
    sensor.gain = static_cast<float>(clinical.gain(t));
    sensor.smoke = static_cast<float>(std::max(clinical.smoke(t), events.smoke(t)));
    sensor.smoke_fill = static_cast<float>(events.smoke_fill(t));
    sensor.time = t;
    cv::Mat frame;
    if (blackout) {
      // The scope is out of the body: nothing of the scene, no instrument to mask.
      frame = events.blackout_frame(i);
      if (config.writes_masks()) mask = cv::Mat(k.height, k.width, CV_8U, cv::Scalar(0));
    } else {
      frame = renderer.render(exposure_poses, states, sensor, static_cast<std::uint64_t>(i),
                              config.writes_masks() ? &mask : nullptr);
    }
    if (compression == "jpeg") frame = jpeg_roundtrip(frame, clinical.jpeg_quality());
    if (h264) {
      h264->add(frame);
    } else {
      writer.write_frame(i, frame);
    }
    if (config.writes_masks()) writer.write_mask(i, mask);
    if (config.depth) writer.write_depth(i, renderer.depth(T));
    if (!blackout) renderer.add_views(T, views, config.writes_masks() ? &mask : nullptr);
    if ((i + 1) % report_every == 0 || i + 1 == config.frames) {
      std::ostringstream o;
      o.precision(3);
      o << "frame " << (i + 1) << "/" << config.frames << " (" << std::lround(100.0 * (i + 1) / config.frames)
        << "%), " << seconds_since(t0) << " s";
      say(o.str());
    }
  }
  if (h264) {
    h264->finish([&](int index, const cv::Mat& decoded) { writer.write_frame(index, decoded); });
    say("H.264 round trip of the frames done, " + std::to_string(seconds_since(t0)) + " s");
  }

  std::size_t seen = 0;
  for (auto v : views) seen += v > 0 ? 1 : 0;
  writer.write_groundtruth(poses);
  writer.write_calibration(k);
  if (config.miscalibrate) writer.write_given_calibration(clinical.given_calibration(k));
  TriangleMesh surface = make_surface(scene, texture, views);
  if (config.breathing) {
    ScalarField f{"breathing_mm", std::vector<float>(surface.vertices.size(), 0.0f)};
    for (std::size_t v = 0; v < surface.vertices.size(); ++v) {
      f.values[v] = static_cast<float>(clinical.breathing_amplitude() *
                                       scene.wall_weight(surface.vertices[v].x(), surface.vertices[v].y()));
    }
    surface.scalars.push_back(std::move(f));
  }
  writer.write_surface(surface);
  if (!events.empty()) writer.write_text("events.txt", events.events_file());
  writer.write_readme(k, scene, ro.exposure, texture.smooth_fraction(), seen,
                      clinical.readme_section(compression, k, glints ? glints->size() : 0) + events.readme_section());

  SynthSummary s;
  s.frames = config.frames;
  s.seconds = seconds_since(t0);
  s.seen_vertices = seen;
  s.total_vertices = views.size();
  std::ostringstream o;
  o.precision(3);
  o << "done: " << s.frames << " frames in " << s.seconds << " s; " << seen << " of " << views.size()
    << " surface vertices seen";
  say(o.str());
  return s;
}

}  // namespace qdslam::synth
