// Placement of the procedure events in the sweep and what each does to poses and frames.
#include "tools/synth/events.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <sstream>

#include "core/base/error.hpp"
#include "tools/synth/noise.hpp"

namespace qdslam::synth {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Nominal lengths (s) of the events inside the sweep, in the order of event_names(); the
// blackout's is SynthConfig::blackout_seconds.
constexpr std::array<double, 4> kInteriorSeconds = {1.0, 2.0, 3.0, 0.5};  // blackout, occlusion, smoke, swing
// They are placed in [5 %, 85 %] of the sweep; the loop takes the rest, at most kLoopMaxS.
constexpr double kWindowBegin = 0.05, kWindowEnd = 0.85;
constexpr double kLoopMaxS = 5.0;
constexpr double kTrocarMm = 150.0;  // the scope pivots here, behind its tip, when it swings
constexpr double kOcclusionFraction = 0.4;
constexpr double kBlackoutNoise = 1.0;              // grey levels
const Eigen::Vector3d kBlackoutBgr(3.0, 3.2, 4.4);  // the inside of the trocar: dark, faintly warm

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

double smootherstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * x * (x * (x * 6.0 - 15.0) + 10.0);
}

std::string allowed_events() {
  std::string s;
  for (const auto& n : event_names()) s += n + ", ";
  return s + "all";
}

std::size_t event_index(const std::string& name) {
  const auto& names = event_names();
  return static_cast<std::size_t>(std::find(names.begin(), names.end(), name) - names.begin());
}

}  // namespace

const std::vector<std::string>& event_names() {
  static const std::vector<std::string> names = {"blackout", "occlusion", "smoke", "swing", "loop"};
  return names;
}

const char* event_parameter(const std::string& kind) {
  if (kind == "blackout") return "black level (mean of B, G, R), grey levels";
  if (kind == "occlusion") return "fraction of the image covered";
  if (kind == "smoke") return "peak veil strength";
  if (kind == "swing") return "peak angle about the trocar, deg";
  if (kind == "loop") return "distance from the loop's first pose to the start pose, mm";
  return "";
}

std::vector<std::string> parse_event_list(const std::string& list) {
  const auto& names = event_names();
  std::vector<bool> want(names.size(), false);
  if (list.empty() || list.back() == ',') {
    throw ConfigError("--events '" + list + "' has an empty event name; give a comma-separated list of " +
                      allowed_events());
  }
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto b = item.find_first_not_of(" \t"), e = item.find_last_not_of(" \t");
    item = b == std::string::npos ? std::string() : item.substr(b, e - b + 1);
    if (item.empty()) {
      throw ConfigError("--events '" + list + "' has an empty event name; give a comma-separated list of " +
                        allowed_events());
    }
    if (item == "all") {
      std::fill(want.begin(), want.end(), true);
      continue;
    }
    const std::size_t k = event_index(item);
    if (k == names.size()) {
      throw ConfigError("--events '" + list + "': '" + item + "' is not one of " + allowed_events());
    }
    want[k] = true;
  }
  std::vector<std::string> out;
  for (std::size_t k = 0; k < names.size(); ++k)
    if (want[k]) out.push_back(names[k]);
  return out;
}

EventSchedule::EventSchedule(const SynthConfig& config, const SweepTrajectory& sweep, const CameraIntrinsics& k)
    : sweep_(&sweep), config_(config), k_(k) {
  if (config.events.empty()) return;
  const int n = config.frames;
  const double fps = config.fps;
  SplitMix rng(hash_combine(config.seed, 0xe7e475));
  // The four events inside the sweep get slots in a seeded order; all four are placed whichever
  // are asked for, so that an event falls on the same frames alone or with the others.
  std::array<int, 4> order = {0, 1, 2, 3};
  for (int i = 3; i > 0; --i)
    std::swap(order[static_cast<std::size_t>(i)], order[rng.next() % static_cast<std::uint64_t>(i + 1)]);
  const int begin = std::max(1, static_cast<int>(std::ceil(kWindowBegin * (n - 1))));
  const int end = static_cast<int>(std::floor(kWindowEnd * (n - 1)));  // exclusive
  const int room = end - begin;
  std::array<int, 4> len{};
  int total = 0;
  for (std::size_t e = 0; e < len.size(); ++e) {
    const double seconds = e == 0 ? config.blackout_seconds : kInteriorSeconds[e];
    len[e] = std::max(1, static_cast<int>(std::lround(seconds * fps)));
    total += len[e];
  }
  // A short sequence shrinks them in proportion, keeping 15 % of the room for the gaps.
  if (total > 0.85 * room) {
    const double shrink = 0.85 * room / total;
    total = 0;
    for (int& l : len) {
      l = std::max(1, static_cast<int>(std::floor(l * shrink)));
      total += l;
    }
  }
  if (total > room) {
    throw ConfigError("--frames " + std::to_string(n) + " is too few to hold --events; give at least 30");
  }
  std::array<double, 5> gap_weight{};
  double weight_sum = 0.0;
  for (double& w : gap_weight) weight_sum += (w = rng.uniform(0.5, 1.5));
  const int free = room - total;
  std::array<Window, 4> slot{};
  int at = begin + static_cast<int>(std::floor(free * gap_weight[0] / weight_sum));
  for (std::size_t j = 0; j < order.size(); ++j) {
    const auto e = static_cast<std::size_t>(order[j]);
    slot[e] = {at, at + len[e] - 1};
    at += len[e] + static_cast<int>(std::floor(free * gap_weight[j + 1] / weight_sum));
  }
  blackout_level_ = (kBlackoutBgr.x() + kBlackoutBgr.y() + kBlackoutBgr.z()) / 3.0;
  {
    // The occluder: a thick grey shaft right in front of the lens, entering from the left or
    // right, a little tilted, its tip pushed in until it covers kOcclusionFraction of the image.
    SplitMix orng(hash_combine(config.seed, 0x0cc1d));
    const double side = orng.uniform() < 0.5 ? -1.0 : 1.0;
    const double tilt = orng.uniform(-0.45, 0.45);
    occ_dir_ = Eigen::Vector2d(-side * std::cos(tilt), std::sin(tilt));
    occ_depth_ = orng.uniform(25.0, 35.0);
    const double h_n = k.height / k.fy;  // image height in normalised units
    occ_radius_ = 0.32 * h_n;
    const Eigen::Vector2d c0(0.0, orng.uniform(-0.15, 0.15) * h_n);
    for (double& p : occ_phase_) p = orng.uniform(0.0, kTwoPi);
    // Coverage of a pinhole grid of pixel centres for the tip at c0 + s * dir: grows with s.
    auto coverage = [&](double s) {
      occ_tip_ = c0 + s * occ_dir_;
      const InstrumentCaster caster(occluder_parts_c(-1.0), k.fx, k.fy, k.cx, k.cy, 2.0);
      constexpr int kGrid = 64;
      int hit = 0;
      for (int gy = 0; gy < kGrid; ++gy)
        for (int gx = 0; gx < kGrid; ++gx) {
          const double u = (gx + 0.5) * k.width / kGrid - 0.5, v = (gy + 0.5) * k.height / kGrid - 0.5;
          hit +=
              caster.cast(static_cast<float>((u - k.cx) / k.fx), static_cast<float>((v - k.cy) / k.fy), 1.0f) ? 1 : 0;
        }
      return static_cast<double>(hit) / (kGrid * kGrid);
    };
    const double reach = 2.0 * (k.width / k.fx + h_n);
    for (int grow = 0; grow < 8 && coverage(reach) < kOcclusionFraction + 0.02; ++grow) occ_radius_ *= 1.2;
    double lo = -reach, hi = reach;
    for (int it = 0; it < 30; ++it) {
      const double mid = 0.5 * (lo + hi);
      (coverage(mid) < kOcclusionFraction ? lo : hi) = mid;
    }
    occ_fraction_ = coverage(hi);
  }
  {
    SplitMix srng(hash_combine(config.seed, 0x5e0c2));
    smoke_peak_ = srng.uniform(0.93, 0.97);
    // The swing turns the view towards the middle of the cavity (give or take 40 deg), so that
    // it does not look out over the edge of the scene.
    SplitMix wrng(hash_combine(config.seed, 0x5714a));
    swing_deg_ = wrng.uniform(10.0, 14.0);
    const SE3d T_mid = sweep.pose_at(0.5 * (slot[3].first + slot[3].last) / fps);
    const Eigen::Vector3d to_middle = T_mid.inverse() * Eigen::Vector3d::Zero();
    const double towards = std::atan2(to_middle.y(), to_middle.x()) + wrng.uniform(-0.7, 0.7);
    // A rotation about (-sin a, cos a, 0) turns the optical axis towards image direction a.
    swing_axis_angle_ = towards + 0.5 * std::numbers::pi;
  }

  auto add = [&](const std::string& kind, Window w, double parameter) {
    events_.push_back({kind, w.first, w.last, parameter});
  };
  if (config.has_event("blackout")) {
    blackout_ = slot[0];
    add("blackout", blackout_, blackout_level_);
  }
  if (config.has_event("occlusion")) {
    occlusion_ = slot[1];
    add("occlusion", occlusion_, occ_fraction_);
  }
  if (config.has_event("smoke")) {
    smoke_ = slot[2];
    add("smoke", smoke_, smoke_peak_);
  }
  if (config.has_event("swing")) {
    swing_ = slot[3];
    add("swing", swing_, swing_deg_);
  }
  if (config.has_event("loop")) {
    const int back = std::max(2, static_cast<int>(std::min(std::lround(0.15 * (n - 1)), std::lround(kLoopMaxS * fps))));
    loop_ = {n - back, n - 1};
    loop_goal_ = sweep.pose_at(0.0);
    loop_mm_ = (sweep.pose_at((loop_.first - 1) / fps).translation() - loop_goal_.translation()).norm();
    add("loop", loop_, loop_mm_);
  }
  std::sort(events_.begin(), events_.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
}

double EventSchedule::window_phase(const Window& w, double t) const {
  const double t0 = (w.first - 1) / config_.fps, t1 = (w.last + 1) / config_.fps;
  return (t - t0) / (t1 - t0);
}

SE3d EventSchedule::pose_at(double t) const {
  SE3d T = sweep_->pose_at(t);
  if (swing_.last >= swing_.first) {
    const double u = window_phase(swing_, t);
    if (u > 0.0 && u < 1.0) {
      // A swing of the scope about its trocar and back: the view turns and the tip moves the
      // same way, fastest half way out and half way back.
      const double angle = swing_deg_ * std::numbers::pi / 180.0 * 0.5 * (1.0 - std::cos(kTwoPi * u));
      const Eigen::Vector3d axis(std::cos(swing_axis_angle_), std::sin(swing_axis_angle_), 0.0);
      const Eigen::Vector3d pivot(0.0, 0.0, -kTrocarMm);
      SE3d M = SE3d::Identity();
      M.linear() = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
      M.translation() = pivot - M.linear() * pivot;
      T = T * M;
    }
  }
  if (loop_.last >= loop_.first) {
    const double t0 = (loop_.first - 1) / config_.fps, t1 = loop_.last / config_.fps;
    if (t > t0) {
      const double w = smootherstep((t - t0) / (t1 - t0));
      if (w >= 1.0) return loop_goal_;
      const Eigen::Quaterniond qa(T.linear()), qb(loop_goal_.linear());
      SE3d out = SE3d::Identity();
      out.linear() = qa.slerp(w, qb).toRotationMatrix();
      out.translation() = (1.0 - w) * T.translation() + w * loop_goal_.translation();
      return out;
    }
  }
  return T;
}

Trajectory EventSchedule::sample(int frames, double fps) const {
  return sample_frames(frames, fps, [this](double t) { return pose_at(t); });
}

cv::Mat EventSchedule::blackout_frame(int frame) const {
  cv::Mat noise(k_.height, k_.width, CV_32FC3);
  cv::RNG rng(hash_combine(hash_combine(config_.seed, 0xb1ac0), static_cast<std::uint64_t>(frame)) | 1u);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, kBlackoutNoise);
  noise += cv::Scalar(kBlackoutBgr.x(), kBlackoutBgr.y(), kBlackoutBgr.z());
  cv::Mat out;
  noise.convertTo(out, CV_8UC3);
  return out;
}

double EventSchedule::smoke(double t) const {
  if (smoke_.last < smoke_.first) return 0.0;
  const double u = window_phase(smoke_, t);
  if (u <= 0.0 || u >= 1.0) return 0.0;
  // Dense cautery smoke: fills the view within a fifth of the episode, stays, then clears.
  const double env = u < 0.2 ? smoothstep(u / 0.2) : 1.0 - smoothstep((u - 0.6) / 0.4);
  return smoke_peak_ * env;
}

std::vector<Capsule> EventSchedule::occluder_parts_c(double t) const {
  // t < 0: the occluder at rest (for sizing it).
  Eigen::Vector2d tip = occ_tip_;
  if (t >= 0.0) {
    const double h_n = k_.height / k_.fy;
    tip += 0.03 * h_n *
           Eigen::Vector2d(std::sin(kTwoPi * 0.7 * t + occ_phase_[0]), std::sin(kTwoPi * 0.45 * t + occ_phase_[1]));
  }
  const Eigen::Vector2d start = tip - 10.0 * occ_dir_;
  const auto z = static_cast<float>(occ_depth_);
  Capsule c;
  c.a = Eigen::Vector3f(static_cast<float>(start.x()) * z, static_cast<float>(start.y()) * z, z);
  c.b = Eigen::Vector3f(static_cast<float>(tip.x()) * z, static_cast<float>(tip.y()) * z, z);
  c.radius = static_cast<float>(occ_radius_) * z;
  // Shaded like the graspers' steel as if it were at the usual working distance (~90 mm):
  // the light falls off with 1/r^2, so this close the same steel would be blown out.
  const float near = (z / 90.0f) * (z / 90.0f);
  c.albedo = 0.08f * near;
  c.specular = 0.9f * near;
  return {c};
}

std::optional<Instrument> EventSchedule::occluder(int frame, double t, const SE3d& T_w_c) const {
  if (!in(occlusion_, frame)) return std::nullopt;
  Instrument ins;
  for (Capsule c : occluder_parts_c(t)) {
    c.a = (T_w_c * c.a.cast<double>()).cast<float>();
    c.b = (T_w_c * c.b.cast<double>()).cast<float>();
    ins.parts.push_back(c);
  }
  return ins;
}

std::string EventSchedule::events_file() const {
  std::ostringstream o;
  o.precision(6);
  o << "# qdslam-synth procedure events: kind first_frame last_frame parameter\n"
    << "# frames are 0-based indices of frames/NNNNNN.png, last_frame inclusive; the parameter is\n";
  for (const auto& e : event_names()) o << "#   " << e << ": " << event_parameter(e) << "\n";
  for (const auto& e : events_) o << e.kind << " " << e.first << " " << e.last << " " << e.parameter << "\n";
  return o.str();
}

std::string EventSchedule::readme_section() const {
  std::ostringstream o;
  o.precision(4);
  if (config_.long_sweep) {
    o << "\nLong sweep\n----------\n"
      << "The sweep is a figure of eight over the cavity: one crossing every " << config_.pass_seconds
      << " s, alternately left to right\nand back, one up-and-down across the organs per crossing, so every crossing "
      << "revisits the tissue\nof the ones before from another direction. Distance, pan, tilt and roll keep varying "
      << "from pass to pass.\n";
  }
  if (config_.retrace_seconds > 0.0) {
    o << "\nRetraced path\n-------------\n"
      << "The camera goes over the sweep's first " << config_.retrace_seconds
      << " s forward, then back over the same path, and so on for\nall the frames (the pose at time t is the "
      << "sweep's pose at a triangle wave of t): after the first\n"
      << config_.retrace_seconds
      << " s the views repeat, so a map of them stops growing. Instruments, breathing and the other\neffects keep "
         "their own time.\n";
  }
  if (events_.empty()) return o.str();
  const double fps = config_.fps;
  o << "\nProcedure events\n----------------\n"
    << "Placed from the seed; events.txt lists them (kind, first frame, last frame inclusive, parameter).\n";
  for (const auto& e : events_) {
    o << "* " << e.kind << ": frames " << e.first << "-" << e.last << " (" << e.first / fps << "-" << (e.last + 1) / fps
      << " s): ";
    if (e.kind == "blackout") {
      o << "the scope is pulled out: nearly black frames (black level " << e.parameter << ", noise sigma "
        << kBlackoutNoise << ").\n  groundtruth.tum goes on along the sweep"
        << (config_.depth ? ", depth/ is the tissue's along it" : "") << "; 'views' does not count these frames.\n";
    } else if (e.kind == "occlusion") {
      o << "a thick grey instrument " << occ_depth_ << " mm in front of the lens covers " << 100.0 * e.parameter
        << " % of the image,\n  moving slightly; masks/NNNNNN.png (8-bit) is 255 where it covers any part of the "
           "pixel.\n";
    } else if (e.kind == "smoke") {
      o << "a dense smoke episode (peak veil " << e.parameter << ", the gaps between billows " << 100.0 * kSmokeFill
        << " % filled).\n";
    } else if (e.kind == "swing") {
      o << "the scope swings " << e.parameter << " deg about its trocar (" << kTrocarMm
        << " mm behind the tip) and back, motion\n  blurred (" << config_.blur_samples << " sub-frames over "
        << config_.shutter << " of the frame interval); the poses are the swung ones.\n";
    } else {
      o << "the camera returns smoothly to the first frame's pose (" << e.parameter
        << " mm away when the return starts);\n  the last frame's pose is the first frame's.\n";
    }
  }
  return o.str();
}

}  // namespace qdslam::synth
