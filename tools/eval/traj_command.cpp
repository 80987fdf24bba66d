// qdslam-eval traj: load, evaluate, report (see commands.hpp).
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/io/tum.hpp"
#include "plots.hpp"

namespace qdslam {
namespace {

std::string fmt_number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

double rotation_deg(const Eigen::Matrix3d& R) { return Eigen::AngleAxisd(R).angle() * 180.0 / M_PI; }

void print_stats(const char* name, const ErrorStats& s, const char* unit) {
  std::printf("  %-22s rmse %-11s mean %-11s median %-11s max %-11s %s\n", name, fmt_number(s.rmse).c_str(),
              fmt_number(s.mean).c_str(), fmt_number(s.median).c_str(), fmt_number(s.max).c_str(), unit);
}

}  // namespace

void write_json_file(const std::string& path, const nlohmann::json& j) {
  std::ofstream out(path);
  if (!out) throw IoError(path + ": cannot open for writing");
  out << j.dump(2) << "\n";
  if (!out) throw IoError(path + ": write failed");
}

void run_traj(const TrajCommand& c) {
  const Trajectory gt = read_tum(c.gt);
  const Trajectory est = read_tum(c.est);
  TrajectoryEvalOptions o;
  o.alignment = parse_trajectory_alignment(c.align);
  o.max_dt = c.max_dt;
  o.rpe_delta_frames = c.rpe_delta;
  o.rpe_delta_seconds = c.rpe_delta_time;
  const TrajectoryEvalResult r = evaluate_trajectory(est, gt, o);

  std::printf("qdslam-eval traj\n");
  std::printf("  ground truth  %s: %zu poses\n", c.gt.c_str(), r.gt_poses);
  std::printf("  estimate      %s: %zu poses, %zu matched (max dt %s s)\n", c.est.c_str(), r.est_poses, r.matched,
              fmt_number(o.max_dt).c_str());
  const Eigen::Vector3d& t = r.alignment.t;
  std::printf("  alignment     %s: scale %s, rotation %s deg, translation (%s, %s, %s)\n",
              to_string(o.alignment).c_str(), fmt_number(r.alignment.s).c_str(),
              fmt_number(rotation_deg(r.alignment.R)).c_str(), fmt_number(t.x()).c_str(), fmt_number(t.y()).c_str(),
              fmt_number(t.z()).c_str());
  print_stats("ATE (GT units)", r.ate, "");
  std::printf("  ATE rmse is %s %% of the %s GT path over the matched span\n", fmt_number(r.ate_rmse_percent).c_str(),
              fmt_number(r.gt_path_length).c_str());
  if (r.rpe) {
    std::printf("  RPE over %s (%zu pairs):\n", r.rpe->delta.c_str(), r.rpe->translation.count);
    print_stats("  translation", r.rpe->translation, "(GT units)");
    print_stats("  rotation", r.rpe->rotation_deg, "deg");
  } else {
    std::printf("  RPE: too few matched poses for the delta\n");
  }

  if (!c.json.empty()) {
    nlohmann::json j = r;
    j["command"] = "traj";
    j["inputs"] = {{"gt", c.gt}, {"est", c.est}};
    write_json_file(c.json, j);
    std::printf("  wrote %s\n", c.json.c_str());
  }
  if (!c.plot.empty()) {
    write_trajectory_plot(c.plot, r);
    std::printf("  wrote %s\n", c.plot.c_str());
  }
}

}  // namespace qdslam
