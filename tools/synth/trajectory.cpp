// Exploration sweep: a look-at camera orbiting a target that travels over the organs.
#include "tools/synth/trajectory.hpp"

#include <cmath>
#include <numbers>

#include "core/base/error.hpp"
#include "tools/synth/noise.hpp"

namespace qdslam::synth {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
double rad(double deg) { return deg * std::numbers::pi / 180.0; }

}  // namespace

SweepTrajectory::SweepTrajectory(const Scene& scene, std::uint64_t seed, double duration_s, double pass_s,
                                 double retrace_s)
    : scene_(&scene), duration_(duration_s), pass_(pass_s), retrace_(retrace_s) {
  if (!(duration_s > 0.0)) throw InputError("sweep duration must be positive, got " + std::to_string(duration_s));
  if (!(pass_s >= 0.0)) throw InputError("sweep pass duration must not be negative, got " + std::to_string(pass_s));
  if (!(retrace_s >= 0.0))
    throw InputError("sweep retrace period must not be negative, got " + std::to_string(retrace_s));
  SplitMix rng(hash_combine(seed, 0x7a11));
  for (double& p : phase_) p = rng.uniform(-0.35, 0.35);
  // Hand tremor and small corrections: a few cycles per sweep, millimetres and a degree or so.
  auto make = [&](double amp) {
    std::vector<Wiggle> w;
    for (int k = 0; k < 3; ++k) w.push_back({amp * rng.uniform(0.4, 1.0), rng.uniform(2.0, 7.0), rng.uniform(0.0, kTwoPi)});
    return w;
  };
  wx_ = make(1.6);
  wy_ = make(1.6);
  wd_ = make(3.0);
  wpan_ = make(rad(1.2));
  wtilt_ = make(rad(1.2));
  wroll_ = make(rad(1.0));
}

double SweepTrajectory::wiggle(const std::vector<Wiggle>& w, double s) const {
  double v = 0.0;
  for (const auto& c : w) v += c.amplitude * std::sin(kTwoPi * c.cycles * s + c.phase);
  return v;
}

double SweepTrajectory::path_time(double t) const {
  if (!(retrace_ > 0.0)) return t;
  // A triangle wave: 0 -> retrace_ -> 0 every 2 retrace_; continuous (the motion reverses at the
  // ends, as a hand sweeping back does), and reflected below 0 for the poses just before the start.
  double m = std::fmod(t, 2.0 * retrace_);
  if (m < 0.0) m += 2.0 * retrace_;
  return m <= retrace_ ? m : 2.0 * retrace_ - m;
}

Eigen::Vector3d SweepTrajectory::target_at(double t) const {
  t = path_time(t);
  const double s = phase(t);
  double x = 0.0, y = 0.0;
  if (pass_ > 0.0) {
    // A Lissajous figure of eight: across the cavity and back every two passes, one up-and-down
    // per pass, so that y is fastest where x turns and the paths of successive passes cross
    // over the middle of the cavity.
    x = -50.0 * std::cos(std::numbers::pi * s) + 5.0 * std::sin(kTwoPi * 0.8 * s + phase_[0]) + wiggle(wx_, s);
    y = 4.0 + 30.0 * std::sin(kTwoPi * s + 0.6 + phase_[1]) + wiggle(wy_, s);
  } else {
    // Left to right over the cavity while weaving up and down across the organs; the lateral
    // speed never vanishes, so every stretch of the sweep has parallax.
    x = -50.0 + 100.0 * s + 5.0 * std::sin(kTwoPi * 0.8 * s + phase_[0]) + wiggle(wx_, s);
    y = 4.0 + 30.0 * std::sin(kTwoPi * 1.25 * s + 0.6 + phase_[1]) + wiggle(wy_, s);
  }
  // Aim at the locally averaged surface so creases between organs do not jerk the camera.
  double z = scene_->height(x, y);
  constexpr int kRing = 8;
  for (int k = 0; k < kRing; ++k) {
    const double a = kTwoPi * k / kRing;
    z += scene_->height(x + 12.0 * std::cos(a), y + 12.0 * std::sin(a));
  }
  return {x, y, z / (kRing + 1)};
}

SE3d SweepTrajectory::pose_at(double t) const {
  t = path_time(t);
  const double s = phase(t);
  const Eigen::Vector3d target = target_at(t);
  const double distance = 92.0 + 24.0 * std::sin(kTwoPi * 0.9 * s + 1.1 + phase_[2]) + wiggle(wd_, s);
  // Lean slightly against the direction of travel (looking ahead), pan and tilt around it.
  const double pan = rad(-8.0) + rad(16.0) * std::sin(kTwoPi * 0.6 * s + phase_[3]) + wiggle(wpan_, s);
  const double tilt = rad(14.0) * std::sin(kTwoPi * 0.85 * s + 0.4 + phase_[4]) + wiggle(wtilt_, s);
  const double roll = rad(8.0) * std::sin(kTwoPi * 0.5 * s + phase_[5]) + wiggle(wroll_, s);

  const Eigen::Vector3d u = Eigen::Vector3d(std::tan(pan), std::tan(tilt), 1.0).normalized();
  const Eigen::Vector3d centre = target + distance * u;
  const Eigen::Vector3d z_c = -u;
  // Image right roughly along world +x, image down along world -y.
  Eigen::Vector3d x_c = Eigen::Vector3d::UnitX() - z_c * z_c.x();
  x_c.normalize();
  Eigen::Vector3d y_c = z_c.cross(x_c);
  const double cr = std::cos(roll), sr = std::sin(roll);
  const Eigen::Vector3d x_r = cr * x_c + sr * y_c;
  const Eigen::Vector3d y_r = -sr * x_c + cr * y_c;

  SE3d T = SE3d::Identity();
  T.linear().col(0) = x_r;
  T.linear().col(1) = y_r;
  T.linear().col(2) = z_c;
  T.translation() = centre;
  return T;
}

Trajectory SweepTrajectory::sample(int frames, double fps) const {
  return sample_frames(frames, fps, [this](double t) { return pose_at(t); });
}

}  // namespace qdslam::synth
