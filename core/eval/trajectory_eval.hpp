// Trajectory accuracy: timestamp association, Umeyama alignment (Sim3 for monocular, SE3 for
// metric trajectories), absolute trajectory error (ATE) and relative pose error (RPE).
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/eval/error_stats.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam {

enum class TrajectoryAlignment { kSim3, kSE3 };

// "sim3" / "se3"; parse throws ConfigError naming the value and the allowed ones.
std::string to_string(TrajectoryAlignment a);
TrajectoryAlignment parse_trajectory_alignment(const std::string& name);

struct TrajectoryEvalOptions {
  TrajectoryAlignment alignment = TrajectoryAlignment::kSim3;  // monocular SLAM has no scale
  double max_dt = 0.02;                                        // s, association tolerance
  int rpe_delta_frames = 1;                                    // used when rpe_delta_seconds == 0
  double rpe_delta_seconds = 0.0;                              // > 0: RPE over a time delta instead
};

// One estimate/ground-truth pair: indices into the input trajectories.
struct AssociatedPair {
  std::size_t est = 0;
  std::size_t gt = 0;
};

// Pairs each estimate with a ground-truth pose whose stamp is within max_dt, one-to-one: candidate
// pairs are accepted greedily in order of increasing |Δt| (as TUM's associate.py), so a pose
// never steals a partner that is closer to another one. Both trajectories must be sorted by time
// (InputError naming the first out-of-order index otherwise). Result is sorted by estimate index.
std::vector<AssociatedPair> associate_timestamps(const Trajectory& est, const Trajectory& gt, double max_dt);

struct RpeResult {
  std::string delta;       // "1 frames" or "0.5 s"
  ErrorStats translation;  // GT units, estimate translations scaled by the alignment scale
  ErrorStats rotation_deg;
};

struct TrajectoryEvalResult {
  std::size_t est_poses = 0;
  std::size_t gt_poses = 0;
  std::size_t matched = 0;
  TrajectoryEvalOptions options;
  Sim3 alignment;                 // maps estimate positions into the GT frame
  ErrorStats ate;                 // |s·R·c_est + t − c_gt| over the matched poses
  double gt_path_length = 0.0;    // GT centre path from the first to the last matched GT pose
  double ate_rmse_percent = 0.0;  // ATE RMSE as % of gt_path_length (0 when the path length is 0)
  std::optional<RpeResult> rpe;   // empty when fewer poses were matched than the delta spans

  // Per matched pose, in association order (for plots and exports).
  std::vector<AssociatedPair> pairs;
  std::vector<double> timestamps;  // estimate stamps
  std::vector<Eigen::Vector3d> gt_positions;
  std::vector<Eigen::Vector3d> aligned_positions;
  std::vector<double> ate_errors;
};

// Throws InputError (fewer than 3 matched poses, degenerate positions, unsorted stamps) and
// ConfigError (max_dt <= 0, rpe delta < 1 frame or < 0 s).
TrajectoryEvalResult evaluate_trajectory(const Trajectory& est, const Trajectory& gt,
                                         const TrajectoryEvalOptions& options = {});

// Every summary figure, the options and the alignment; the per-pose arrays are left out.
void to_json(nlohmann::json& j, const TrajectoryEvalResult& r);

}  // namespace qdslam
