// The surgeon-like exploration sweep over the synthetic cavity: a smooth, mostly lateral
// pass over the organs with depth changes, pan/tilt and a little roll, always looking at
// tissue from 60-150 mm and never rotating in place. Continuous in time so that motion
// blur can sample sub-frame poses. The long sweep instead runs a figure of eight over the
// cavity, back and forth one pass after the other, so that a long sequence revisits the same
// tissue from other directions rather than crawling over it once. Either can be retraced: the
// camera goes over the sweep's first seconds forward and back, over the same path, for as long as
// the sequence lasts (a map that stops growing once the path is mapped).
#pragma once

#include <cstdint>
#include <vector>

#include "core/geometry/pose.hpp"
#include "tools/synth/scene.hpp"

namespace qdslam::synth {

// Frame i of a sequence at `fps` is at t = i / fps; `pose_at(t)` gives its T_w_c.
template <class PoseAt>
Trajectory sample_frames(int frames, double fps, const PoseAt& pose_at) {
  Trajectory out;
  out.reserve(static_cast<std::size_t>(frames));
  for (int i = 0; i < frames; ++i) {
    const double t = i / fps;
    out.push_back({t, pose_at(t)});
  }
  return out;
}

class SweepTrajectory {
 public:
  // The whole sweep spans [0, duration_s]; the seed varies the small wiggles and phases.
  // pass_s > 0 makes it the long sweep: one crossing of the cavity every pass_s seconds,
  // alternately left to right and back, for as long as duration_s lasts. retrace_s > 0: the pose
  // at t is the pose at the sweep's time ping-ponging over [0, retrace_s] (t, then back).
  SweepTrajectory(const Scene& scene, std::uint64_t seed, double duration_s, double pass_s = 0.0,
                  double retrace_s = 0.0);

  // T_w_c at time t (seconds); defined (smoothly extrapolated) slightly outside [0, duration].
  SE3d pose_at(double t) const;
  // The point on the surface the optical axis is aimed at, at time t.
  Eigen::Vector3d target_at(double t) const;
  // Poses at t = i / fps, i = 0 .. frames-1.
  Trajectory sample(int frames, double fps) const;
  double duration() const { return duration_; }
  bool long_sweep() const { return pass_ > 0.0; }
  // The time on the sweep that the camera is at at time t (t itself unless retraced).
  double path_time(double t) const;

 private:
  struct Wiggle {
    double amplitude, cycles, phase;  // cycles per sweep
  };
  double wiggle(const std::vector<Wiggle>& w, double s) const;
  // The sweep's phase at t: the fraction of the sweep done, or of one pass for the long sweep.
  double phase(double t) const { return pass_ > 0.0 ? t / pass_ : t / duration_; }

  const Scene* scene_;
  double duration_;
  double pass_ = 0.0;
  double retrace_ = 0.0;
  double phase_[6] = {0, 0, 0, 0, 0, 0};
  std::vector<Wiggle> wx_, wy_, wd_, wpan_, wtilt_, wroll_;
};

}  // namespace qdslam::synth
