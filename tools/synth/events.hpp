// Procedure events of a synthetic sequence, for testing tracking through what happens during
// a laparoscopy: the scope pulled out (blackout), an instrument right in front of the lens
// (occlusion), dense cautery smoke, a fast swing of the scope and back, and the return to the
// start (loop). Each is placed in the sweep from the seed and reported, one line per event, in
// events.txt. Without events the schedule is neutral: poses are the sweep's, nothing changes.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "tools/synth/instruments.hpp"
#include "tools/synth/synth_config.hpp"
#include "tools/synth/trajectory.hpp"

namespace qdslam::synth {

// The event names in their canonical order (the order events.txt and README.txt use).
const std::vector<std::string>& event_names();

// "blackout,smoke" / "all" -> the names, deduplicated, in canonical order. Throws ConfigError
// naming the bad value and the allowed ones.
std::vector<std::string> parse_event_list(const std::string& list);

struct ProcedureEvent {
  std::string kind;        // one of event_names()
  int first = 0;           // first frame it affects
  int last = 0;            // last frame it affects (inclusive)
  double parameter = 0.0;  // see event_parameter()
};

// What an event's parameter is, with its unit.
const char* event_parameter(const std::string& kind);

class EventSchedule {
 public:
  // Places config.events in a sweep of config.frames frames; throws ConfigError if the
  // sequence is too short to hold them.
  EventSchedule(const SynthConfig& config, const SweepTrajectory& sweep, const CameraIntrinsics& k);

  const std::vector<ProcedureEvent>& events() const { return events_; }
  bool empty() const { return events_.empty(); }

  // The camera pose at t: the sweep's, with the swing and the loop applied where they act.
  SE3d pose_at(double t) const;
  Trajectory sample(int frames, double fps) const;

  // Frame i is black: the scope is out of the body (blackout_frame() is its image).
  bool blackout(int frame) const { return in(blackout_, frame); }
  // A nearly black frame with a little sensor noise, deterministic per seed and frame.
  cv::Mat blackout_frame(int frame) const;
  // Frame i needs motion blur although --motion-blur is off (the swing's frames).
  bool blurred(int frame) const { return in(swing_, frame); }
  // Strength of the dense smoke at t in [0, 1); 0 outside its episode.
  double smoke(double t) const;
  // How much of the gap between smoke billows the dense smoke fills, [0, 1].
  double smoke_fill(double t) const { return smoke(t) > 0.0 ? kSmokeFill : 0.0; }
  // The occluder in front of the lens in frame i at exposure time t, in the world frame for
  // the exposure's camera pose T_w_c; none outside the occlusion.
  std::optional<Instrument> occluder(int frame, double t, const SE3d& T_w_c) const;

  // events.txt: a header saying what the columns are, then one line per event.
  std::string events_file() const;
  // The README.txt section on the events (empty without events).
  std::string readme_section() const;

  static constexpr double kSmokeFill = 0.6;

 private:
  struct Window {
    int first = 0, last = -1;  // frames; empty when last < first
  };
  static bool in(const Window& w, int frame) { return frame >= w.first && frame <= w.last; }
  // (0 at the frame before the window, 1 at the frame after it)
  double window_phase(const Window& w, double t) const;
  std::vector<Capsule> occluder_parts_c(double t) const;

  const SweepTrajectory* sweep_;
  SynthConfig config_;
  CameraIntrinsics k_;
  std::vector<ProcedureEvent> events_;
  Window blackout_, occlusion_, smoke_, swing_, loop_;
  double blackout_level_ = 4.0;
  // Occluder: a thick shaft at depth occ_depth_ entering from occ_dir_ (camera frame, unit,
  // in the image plane) with its tip at occ_tip_ (normalised image coordinates).
  double occ_depth_ = 30.0, occ_radius_ = 0.3, occ_fraction_ = 0.4;
  Eigen::Vector2d occ_dir_ = Eigen::Vector2d::UnitX(), occ_tip_ = Eigen::Vector2d::Zero();
  double occ_phase_[2] = {0, 0};
  double smoke_peak_ = 0.95;
  double swing_deg_ = 12.0, swing_axis_angle_ = 0.0;
  SE3d loop_goal_ = SE3d::Identity();
  double loop_mm_ = 0.0;
};

}  // namespace qdslam::synth
