// Trajectory evaluation: association, alignment, ATE and RPE (see trajectory_eval.hpp).
#include "core/eval/trajectory_eval.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <tuple>

#include "core/base/error.hpp"
#include "core/eval/alignment.hpp"

namespace qdslam {
namespace {

void check_sorted(const Trajectory& traj, const char* which) {
  for (std::size_t i = 0; i < traj.size(); ++i) {
    if (!std::isfinite(traj[i].timestamp))
      throw InputError(std::string(which) + " trajectory: timestamp of pose " + std::to_string(i) + " is not finite");
    if (i > 0 && traj[i].timestamp < traj[i - 1].timestamp)
      throw InputError(std::string(which) + " trajectory is not sorted by time: pose " + std::to_string(i) +
                       " is earlier than pose " + std::to_string(i - 1));
  }
}

// Rotation angle in radians; atan2 of sine and cosine parts stays accurate near 0 and π.
double rotation_angle(const Eigen::Matrix3d& R) {
  const Eigen::Vector3d axis(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  return std::atan2(0.5 * axis.norm(), 0.5 * (R.trace() - 1.0));
}

std::string format_delta(const TrajectoryEvalOptions& o) {
  std::ostringstream os;
  if (o.rpe_delta_seconds > 0.0)
    os << o.rpe_delta_seconds << " s";
  else
    os << o.rpe_delta_frames << (o.rpe_delta_frames == 1 ? " frame" : " frames");
  return os.str();
}

std::optional<RpeResult> relative_pose_error(const Trajectory& est, const Trajectory& gt,
                                             const std::vector<AssociatedPair>& pairs, double scale,
                                             const TrajectoryEvalOptions& o) {
  const std::size_t m = pairs.size();
  std::vector<std::pair<std::size_t, std::size_t>> steps;
  if (o.rpe_delta_seconds > 0.0) {
    std::size_t j = 0;
    for (std::size_t k = 0; k < m; ++k) {
      const double t0 = est[pairs[k].est].timestamp;
      // Relative slack absorbs stamps like 0.1 + 0.2 that miss an exact delta by one ulp.
      const double target = t0 + o.rpe_delta_seconds * (1.0 - 1e-9);
      j = std::max(j, k + 1);
      while (j < m && est[pairs[j].est].timestamp < target) ++j;
      if (j == m) break;
      steps.emplace_back(k, j);
    }
  } else {
    const auto d = static_cast<std::size_t>(o.rpe_delta_frames);
    for (std::size_t k = 0; k + d < m; ++k) steps.emplace_back(k, k + d);
  }
  if (steps.empty()) return std::nullopt;

  // The alignment's rotation and translation cancel in relative motions; only its scale remains.
  auto scaled = [scale](const SE3d& T) {
    SE3d out = T;
    out.translation() *= scale;
    return out;
  };
  std::vector<double> trans;
  std::vector<double> rot;
  for (const auto& [a, b] : steps) {
    const SE3d d_gt = gt[pairs[a].gt].T_w_c.inverse() * gt[pairs[b].gt].T_w_c;
    const SE3d d_est = scaled(est[pairs[a].est].T_w_c).inverse() * scaled(est[pairs[b].est].T_w_c);
    const SE3d err = d_gt.inverse() * d_est;
    trans.push_back(err.translation().norm());
    rot.push_back(rotation_angle(err.linear()) * 180.0 / M_PI);
  }
  return RpeResult{format_delta(o), compute_error_stats(trans), compute_error_stats(rot)};
}

}  // namespace

std::string to_string(TrajectoryAlignment a) { return a == TrajectoryAlignment::kSim3 ? "sim3" : "se3"; }

TrajectoryAlignment parse_trajectory_alignment(const std::string& name) {
  if (name == "sim3") return TrajectoryAlignment::kSim3;
  if (name == "se3") return TrajectoryAlignment::kSE3;
  throw ConfigError("align = '" + name + "': allowed values are sim3, se3");
}

std::vector<AssociatedPair> associate_timestamps(const Trajectory& est, const Trajectory& gt, double max_dt) {
  if (!(max_dt > 0.0)) throw ConfigError("max_dt = " + std::to_string(max_dt) + ": must be > 0 s");
  check_sorted(est, "estimated");
  check_sorted(gt, "ground-truth");
  std::vector<std::tuple<double, std::size_t, std::size_t>> candidates;
  auto stamp_less = [](const StampedPose& p, double t) { return p.timestamp < t; };
  for (std::size_t i = 0; i < est.size(); ++i) {
    const double t = est[i].timestamp;
    auto it = std::lower_bound(gt.begin(), gt.end(), t - max_dt, stamp_less);
    for (; it != gt.end() && it->timestamp <= t + max_dt; ++it)
      candidates.emplace_back(std::abs(it->timestamp - t), i, static_cast<std::size_t>(it - gt.begin()));
  }
  std::sort(candidates.begin(), candidates.end());
  std::vector<char> est_used(est.size(), 0);
  std::vector<char> gt_used(gt.size(), 0);
  std::vector<AssociatedPair> pairs;
  for (const auto& [dt, i, j] : candidates) {
    if (est_used[i] || gt_used[j]) continue;
    est_used[i] = gt_used[j] = 1;
    pairs.push_back({i, j});
  }
  std::sort(pairs.begin(), pairs.end(), [](const AssociatedPair& a, const AssociatedPair& b) { return a.est < b.est; });
  return pairs;
}

TrajectoryEvalResult evaluate_trajectory(const Trajectory& est, const Trajectory& gt,
                                         const TrajectoryEvalOptions& options) {
  if (options.rpe_delta_seconds < 0.0 || !std::isfinite(options.rpe_delta_seconds))
    throw ConfigError("rpe_delta_seconds = " + std::to_string(options.rpe_delta_seconds) + ": must be >= 0");
  if (options.rpe_delta_seconds == 0.0 && options.rpe_delta_frames < 1)
    throw ConfigError("rpe_delta_frames = " + std::to_string(options.rpe_delta_frames) + ": must be >= 1");

  TrajectoryEvalResult r;
  r.options = options;
  r.est_poses = est.size();
  r.gt_poses = gt.size();
  r.pairs = associate_timestamps(est, gt, options.max_dt);
  r.matched = r.pairs.size();
  if (r.matched < 3) {
    std::ostringstream os;
    os << "only " << r.matched << " of " << est.size()
       << " estimated poses have a ground-truth pose within max_dt = " << options.max_dt
       << " s; at least 3 are needed for the alignment";
    throw InputError(os.str());
  }

  std::vector<Eigen::Vector3d> src;
  std::vector<Eigen::Vector3d> dst;
  for (const auto& p : r.pairs) {
    src.push_back(est[p.est].T_w_c.translation());
    dst.push_back(gt[p.gt].T_w_c.translation());
    r.timestamps.push_back(est[p.est].timestamp);
  }
  r.alignment = umeyama_alignment(src, dst, options.alignment == TrajectoryAlignment::kSim3);

  r.gt_positions = dst;
  for (std::size_t k = 0; k < src.size(); ++k) {
    r.aligned_positions.push_back(r.alignment * src[k]);
    r.ate_errors.push_back((r.aligned_positions.back() - dst[k]).norm());
  }
  r.ate = compute_error_stats(r.ate_errors);

  std::size_t first = gt.size();
  std::size_t last = 0;
  for (const auto& p : r.pairs) {
    first = std::min(first, p.gt);
    last = std::max(last, p.gt);
  }
  for (std::size_t k = first; k < last; ++k)
    r.gt_path_length += (gt[k + 1].T_w_c.translation() - gt[k].T_w_c.translation()).norm();
  r.ate_rmse_percent = r.gt_path_length > 0.0 ? 100.0 * r.ate.rmse / r.gt_path_length : 0.0;

  r.rpe = relative_pose_error(est, gt, r.pairs, r.alignment.s, options);
  return r;
}

void to_json(nlohmann::json& j, const TrajectoryEvalResult& r) {
  j = nlohmann::json{
      {"options",
       {{"alignment", to_string(r.options.alignment)},
        {"max_dt", r.options.max_dt},
        {"rpe_delta_frames",
         r.options.rpe_delta_seconds > 0.0 ? nlohmann::json() : nlohmann::json(r.options.rpe_delta_frames)},
        {"rpe_delta_seconds",
         r.options.rpe_delta_seconds > 0.0 ? nlohmann::json(r.options.rpe_delta_seconds) : nlohmann::json()}}},
      {"est_poses", r.est_poses},
      {"gt_poses", r.gt_poses},
      {"matched", r.matched},
      {"alignment", r.alignment},
      {"ate", r.ate},
      {"gt_path_length", r.gt_path_length},
      {"ate_rmse_percent_of_path", r.ate_rmse_percent},
  };
  if (r.rpe) {
    j["rpe"] = {{"delta", r.rpe->delta},
                {"pairs", r.rpe->translation.count},
                {"translation", r.rpe->translation},
                {"rotation_deg", r.rpe->rotation_deg}};
  } else {
    j["rpe"] = nullptr;
  }
}

}  // namespace qdslam
