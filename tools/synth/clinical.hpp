// The time-varying conditions of a clinical-realism sequence, all drawn from the seed: the
// breathing of the abdominal wall, the auto-exposure gain, smoke episodes, the surgical
// instruments' motion and the wrong calibration handed to a run. Each effect has its own
// hash stream, so switching one on or off leaves the others' values unchanged.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry/camera.hpp"
#include "tools/synth/instruments.hpp"
#include "tools/synth/synth_config.hpp"
#include "tools/synth/trajectory.hpp"

namespace qdslam::synth {

// A window of the sequence in which smoke builds up, lingers and clears.
struct SmokeEpisode {
  double start = 0.0, duration = 0.0;  // seconds
  double peak = 0.0;                   // veil strength at its height, (0, 1)
};

// An instrument's entry and exit (seconds) and what its motion is made of.
struct InstrumentPlan {
  Eigen::Vector3d port = Eigen::Vector3d::Zero();  // trocar: the pivot in the abdominal wall (world)
  double enter = 0.0, leave = 0.0;                  // the tip is fully in between these
  double ramp = 1.0;                                // seconds to insert / retract
  double lag = 0.0;                                 // the tip follows the camera's target this late
  Eigen::Vector2d offset = Eigen::Vector2d::Zero();  // mm from the camera's target
  double phase[4] = {0, 0, 0, 0};
  double grasp_hz = 0.5;                             // jaw opening and closing
};

class ClinicalSchedule {
 public:
  ClinicalSchedule(const SynthConfig& config, const Scene& scene, const SweepTrajectory& sweep);

  // Breathing displacement of the abdominal wall at time t, mm along the surface normal,
  // to be scaled by Scene::wall_weight; in [0, breathing_amplitude()], 0 at end-exhale.
  double breathing_mm(double t) const;
  double breathing_amplitude() const { return breath_amplitude_; }
  double breathing_hz() const { return breath_hz_; }

  // Global sensor gain (auto-exposure) at t; 1 without exposure changes.
  double gain(double t) const;
  // Smoke veil strength at t in [0, 1); 0 without smoke.
  double smoke(double t) const;
  const std::vector<SmokeEpisode>& smoke_episodes() const { return smoke_; }

  // The instruments in view at t (world frame); those not yet entered or already gone are
  // left out.
  std::vector<Instrument> instruments(double t) const;
  const std::vector<InstrumentPlan>& instrument_plans() const { return plans_; }

  // The distortion the frames are rendered with: with --miscalibrate and no k1 configured, a
  // seeded barrel k1 (the one calibration_given.yaml leaves out).
  Distortion rendered_distortion() const { return rendered_dist_; }
  // The perturbed calibration a run is handed: focal scaled by 1 + focal_change(), principal
  // point shifted, k1 set to 0.
  CameraIntrinsics given_calibration(const CameraIntrinsics& truth) const;
  double focal_change() const { return focal_change_; }

  // The JPEG quality of --compression jpeg: the configured one, else seeded in [70, 85].
  int jpeg_quality() const { return jpeg_quality_; }

  // The README.txt section on the clinical effects (empty when none is on): what each does
  // with its seeded values, the extra files, and what the ground truth does and does not
  // cover. `compression` is the one used (none, jpeg or h264).
  std::string readme_section(const std::string& compression, const CameraIntrinsics& truth,
                             std::size_t glint_sites) const;

 private:
  const SynthConfig config_;
  const Scene* scene_;
  const SweepTrajectory* sweep_;
  double duration_ = 1.0;
  double breath_amplitude_ = 0.0, breath_hz_ = 0.25, breath_phase_ = 0.0;
  std::vector<std::pair<double, double>> exposure_steps_;  // (time, target gain), the first at t = 0
  std::vector<SmokeEpisode> smoke_;
  std::vector<InstrumentPlan> plans_;
  Distortion rendered_dist_{0, 0, 0, 0, 0};
  double focal_change_ = 0.0, cx_shift_ = 0.0, cy_shift_ = 0.0;
  int jpeg_quality_ = 80;
};

}  // namespace qdslam::synth
