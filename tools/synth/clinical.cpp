// Seeded schedules of the clinical-realism effects and the perturbed calibration.
#include "tools/synth/clinical.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>

#include "tools/synth/noise.hpp"

namespace qdslam::synth {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kExposureLag = 0.25;  // s: an auto-exposure loop settles in a few frames

// Smooth 0 -> 1 over [0, 1].
double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

}  // namespace

void apply_clinical_preset(SynthConfig& c) {
  c.clinical = true;
  // JPEG, not H.264: x264 behind OpenCV's FFmpeg writer encodes identical frames to
  // different bitstreams from one run to the next in the same process (its threading cannot
  // be set through OpenCV 4.6), and the preset must stay byte-identical per seed.
  c.compression = "jpeg";
  c.miscalibrate = true;
  c.sparkles = 120.0;
  c.instruments = 2;
  c.smoke = true;
  c.exposure_changes = true;
  c.breathing = true;
}

ClinicalSchedule::ClinicalSchedule(const SynthConfig& config, const Scene& scene, const SweepTrajectory& sweep)
    : config_(config), scene_(&scene), sweep_(&sweep), duration_(sweep.duration()) {
  const std::uint64_t seed = config.seed;
  {
    SplitMix rng(hash_combine(seed, 0xb4ea7));
    breath_amplitude_ = config.breathing ? rng.uniform(1.6, 2.4) : 0.0;
    breath_hz_ = rng.uniform(0.2, 0.3);
    breath_phase_ = rng.uniform(0.0, kTwoPi);
  }
  {
    // Auto exposure reacting to brightness changes: a new target every 1.5-4 s, alternately
    // darker and brighter than nominal, approached with a first-order lag.
    SplitMix rng(hash_combine(seed, 0xe4b05));
    exposure_steps_.push_back({0.0, 1.0});
    double t = rng.uniform(0.15, 0.35) * std::min(duration_, 4.0);
    bool darker = rng.uniform() < 0.5;
    while (config.exposure_changes && t < duration_) {
      exposure_steps_.push_back({t, darker ? rng.uniform(0.5, 0.8) : rng.uniform(1.25, 1.7)});
      darker = !darker;
      t += rng.uniform(0.25, 0.6) * std::min(duration_, 6.0);
    }
  }
  if (config.smoke) {
    // One episode per ~6 s (at least one), each 1.5-3 s, or a third of a short sequence.
    SplitMix rng(hash_combine(seed, 0x5e0ce));
    const int n = std::max(1, static_cast<int>(std::lround(duration_ / 6.0)));
    for (int k = 0; k < n; ++k) {
      SmokeEpisode e;
      e.duration = std::min(rng.uniform(1.5, 3.0), duration_ / 3.0);
      const double slot = duration_ / n;
      e.start = k * slot + rng.uniform(0.1, 0.9) * std::max(slot - e.duration, 0.0);
      e.peak = rng.uniform(0.55, 0.85);
      smoke_.push_back(e);
    }
  }
  {
    SplitMix rng(hash_combine(seed, 0x1257));
    const double hx = 0.5 * scene.options().size_x_mm, hy = 0.5 * scene.options().size_y_mm;
    for (int k = 0; k < config.instruments; ++k) {
      InstrumentPlan p;
      // Ports on the abdominal wall around the cavity, well above the tissue and away from
      // the scope: the left, right and far side.
      const double angle = (k == 0 ? std::numbers::pi : k == 1 ? 0.0 : 0.5 * std::numbers::pi) + rng.uniform(-0.35, 0.35);
      p.port = {0.9 * hx * std::cos(angle), 0.9 * hy * std::sin(angle), rng.uniform(130.0, 160.0)};
      // Instrument k works in its own share of the sequence: it enters, works, leaves.
      const double share = 1.0 / std::max(config.instruments, 1);
      const double start = (k == 0 ? 0.05 : (k * share * 0.8)) + rng.uniform(0.0, 0.1);
      p.enter = duration_ * start;
      p.leave = duration_ * std::min(1.0, start + rng.uniform(0.45, 0.7));
      p.ramp = std::min(1.0, 0.12 * duration_);
      p.lag = std::min(rng.uniform(0.2, 0.8), 0.1 * duration_);
      p.offset = {(k == 0 ? -1.0 : 1.0) * rng.uniform(10.0, 24.0), rng.uniform(-16.0, 16.0)};
      for (double& ph : p.phase) ph = rng.uniform(0.0, kTwoPi);
      p.grasp_hz = rng.uniform(0.3, 0.8);
      plans_.push_back(p);
    }
  }
  {
    SplitMix rng(hash_combine(seed, 0xca11b));
    rendered_dist_ = config.distortion;
    const double k1 = -rng.uniform(0.06, 0.12);
    if (config.miscalibrate && rendered_dist_[0] == 0.0) rendered_dist_[0] = k1;
    focal_change_ = (rng.uniform() < 0.5 ? -1.0 : 1.0) * rng.uniform(0.02, 0.04);
    cx_shift_ = rng.uniform(-5.0, 5.0);
    cy_shift_ = rng.uniform(-5.0, 5.0);
  }
  {
    SplitMix rng(hash_combine(seed, 0x1be6));
    const int seeded = 70 + static_cast<int>(rng.next() % 16);
    jpeg_quality_ = config.jpeg_quality > 0 ? config.jpeg_quality : seeded;
  }
}

double ClinicalSchedule::breathing_mm(double t) const {
  return breath_amplitude_ * 0.5 * (1.0 - std::cos(kTwoPi * breath_hz_ * t + breath_phase_));
}

double ClinicalSchedule::gain(double t) const {
  double g = exposure_steps_.front().second;
  for (std::size_t k = 1; k < exposure_steps_.size(); ++k) {
    const auto [tk, target] = exposure_steps_[k];
    if (t <= tk) break;
    const double end = k + 1 < exposure_steps_.size() ? std::min(t, exposure_steps_[k + 1].first) : t;
    g = target + (g - target) * std::exp(-(end - tk) / kExposureLag);
  }
  return g;
}

double ClinicalSchedule::smoke(double t) const {
  double s = 0.0;
  for (const SmokeEpisode& e : smoke_) {
    const double u = (t - e.start) / e.duration;
    if (u <= 0.0 || u >= 1.0) continue;
    // Cautery smoke builds up fast and clears slowly.
    const double env = u < 0.25 ? smoothstep(u / 0.25) : 1.0 - smoothstep((u - 0.25) / 0.75);
    s = std::max(s, e.peak * env);
  }
  return s;
}

std::vector<Instrument> ClinicalSchedule::instruments(double t) const {
  std::vector<Instrument> out;
  for (const InstrumentPlan& p : plans_) {
    if (t <= p.enter - p.ramp || t >= p.leave + p.ramp) continue;
    // The tip works near where the camera looks, a little behind it in time and offset to
    // its own side, hovering 4-16 mm above the tissue and wandering on its own.
    const Eigen::Vector3d target = sweep_->target_at(t - p.lag);
    const double w = kTwoPi * t;
    const double x = target.x() + p.offset.x() + 6.0 * std::sin(0.23 * w + p.phase[0]);
    const double y = target.y() + p.offset.y() + 6.0 * std::sin(0.31 * w + p.phase[1]);
    const double z = scene_->height(x, y) + 10.0 + 6.0 * std::sin(0.4 * w + p.phase[2]);
    const Eigen::Vector3d work(x, y, z);
    const Eigen::Vector3d axis = (work - p.port).normalized();
    // Inserted from beyond the view (70 mm back along the shaft) and retracted the same way.
    const double in = smoothstep((t - (p.enter - p.ramp)) / p.ramp) * (1.0 - smoothstep((t - p.leave) / p.ramp));
    const Eigen::Vector3d tip = work - (1.0 - in) * 70.0 * axis;
    const double opening = 0.35 * (0.5 + 0.5 * std::sin(kTwoPi * p.grasp_hz * t + p.phase[3]));
    out.push_back(make_grasper(p.port, tip, opening, 0.6 * std::sin(0.17 * w + p.phase[0])));
  }
  return out;
}

CameraIntrinsics ClinicalSchedule::given_calibration(const CameraIntrinsics& truth) const {
  CameraIntrinsics k = truth;
  k.fx *= 1.0 + focal_change_;
  k.fy *= 1.0 + focal_change_;
  k.cx += cx_shift_;
  k.cy += cy_shift_;
  k.dist[0] = 0.0;
  return k;
}

std::string ClinicalSchedule::readme_section(const std::string& compression, const CameraIntrinsics& truth,
                                             std::size_t glint_sites) const {
  const SynthConfig& c = config_;
  if (!c.any_clinical_effect() && !c.clinical) return "";
  std::ostringstream o;
  o.precision(6);
  o << "\nClinical realism\n----------------\n"
    << (c.clinical ? "Made with --clinical (every effect below on unless switched off explicitly).\n"
                   : "Effects switched on one by one (see the command line).\n")
    << "Each effect draws its values from the seed; the same seed and options give the same files.\n";
  o << "* Compression: ";
  if (compression == "h264") {
    o << "H.264 (OpenCV's FFmpeg backend, libx264, 4:2:0 chroma, OpenCV's constant-quality\n"
      << "  setting). The sequence was encoded as one video and decoded again: each frames/*.png\n"
      << "  holds a decoded, compression-degraded frame (blocking, smeared chroma, lost fine texture).\n"
      << "  Unlike every other file, the H.264 frames are not guaranteed byte-identical between runs.\n";
  } else if (compression == "jpeg") {
    o << "JPEG at quality " << jpeg_quality_ << ": each frames/*.png holds the decoded, compression-\n"
      << "  degraded frame (8x8 blocking, 4:2:0 chroma, lost fine texture).\n";
  } else {
    o << "none.\n";
  }
  if (c.miscalibrate) {
    const CameraIntrinsics g = given_calibration(truth);
    o << "* Wrong calibration: calibration.yaml / camera_info.yaml are the TRUE intrinsics the frames\n"
      << "  were rendered with (including radial distortion k1 = " << truth.dist[0] << ").\n"
      << "  calibration_given.yaml / camera_info_given.yaml are what a run should be handed, as with a\n"
      << "  stale or sloppy clinical calibration: focal length " << (focal_change_ > 0 ? "+" : "") << 100.0 * focal_change_
      << " % (fx " << g.fx << ", fy " << g.fy << "), principal point moved by (" << cx_shift_ << ", " << cy_shift_
      << ") px (cx " << g.cx << ", cy " << g.cy << "), and k1 left out (0): the images'\n"
      << "  barrel distortion is not modelled by the given calibration.\n";
  }
  if (c.sparkles > 0.0) {
    o << "* Glistening: " << glint_sites << " glint sites (" << c.sparkles
      << " per cm^2 of wet tissue) fixed on the surface, each with its own\n"
      << "  micro-normal up to 32 deg off the surface normal; a site flashes when its micro-normal\n"
      << "  points at the camera (within ~6 deg), blooming into a 1-3 px saturated spot, so hundreds\n"
      << "  of tiny sparkles come and go as the camera moves, on top of the broad wet highlights.\n";
  }
  if (!plans_.empty()) {
    o << "* Instruments: " << plans_.size() << " graspers (5 mm grey metallic shaft from a trocar in the abdominal\n"
      << "  wall, clevis and two 10 mm jaws that open and close). Each works near where the camera\n"
      << "  looks but moves on its own, hovering 4-16 mm above the tissue; it is inserted from\n"
      << "  outside the view and retracted again:";
    for (std::size_t k = 0; k < plans_.size(); ++k) {
      o << (k ? ";" : "") << " #" << k << " in view " << std::max(0.0, plans_[k].enter - plans_[k].ramp) << "-"
        << std::min(duration_, plans_[k].leave + plans_[k].ramp) << " s";
    }
    o << ".\n";
  }
  if (c.writes_masks()) {
    o << "  masks/NNNNNN.png: 8-bit, 255 where an instrument covers any part of the pixel in frame\n"
      << "  NNNNNN (same names as frames/), else 0. Leave these pixels out of evaluations.\n";
  }
  if (c.smoke) {
    o << "* Smoke / haze episodes (cautery smoke: a grey-white veil, billowing, densest mid-image):";
    for (const SmokeEpisode& e : smoke_) o << " " << e.start << "-" << e.start + e.duration << " s (peak " << e.peak << ")";
    o << ".\n";
  }
  if (c.exposure_changes) {
    o << "* Exposure changes: an auto-exposure gain on the radiance, stepping to a new target and\n"
      << "  settling with a " << kExposureLag << " s lag; targets (time s: gain):";
    for (const auto& [t, g] : exposure_steps_) o << " " << t << ": " << g;
    o << ".\n";
  }
  if (c.breathing) {
    o << "* Breathing: the abdominal wall (Scene wall weight 0 on the floor and organs, rising to 1 on\n"
      << "  the cavity walls) moves along its normal by wall_weight x " << breath_amplitude_ << " mm x (1 - cos(2 pi "
      << breath_hz_ << " Hz t + " << breath_phase_ << "))/2;\n"
      << "  the organs and the floor stay rigid.\n";
  }
  o << "Ground truth: groundtruth.tum, surface.ply" << (c.depth ? " and depth/" : "")
    << " describe the static tissue only:\n"
    << "  the surface at rest (end-exhale: where the breathing wall is at its lowest), without\n"
    << "  instruments. Depth behind an instrument is the tissue's; 'views' counts a vertex only where\n"
    << "  no instrument covered it. On the walls the rendered surface lies up to the breathing\n"
    << "  amplitude times the wall weight off the ground truth"
    << (c.breathing ? " (surface.ply field 'breathing_mm' = that amplitude per vertex)" : "") << ".\n";
  return o.str();
}

}  // namespace qdslam::synth
