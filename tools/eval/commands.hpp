// The qdslam-eval subcommands, separated from the command-line parsing in main.cpp.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/eval/cloud_eval.hpp"
#include "core/eval/trajectory_eval.hpp"

namespace qdslam {

struct TrajCommand {
  std::string gt;
  std::string est;
  std::string align = "sim3";
  double max_dt = 0.02;
  int rpe_delta = 1;
  double rpe_delta_time = 0.0;
  std::string json;
  std::string plot;
};

struct CloudCommand {
  std::string cloud;
  std::string mesh;
  std::string align = "icp";
  std::string init_correspondences;
  std::string init_transform;
  std::optional<double> threshold;
  std::optional<double> coverage_distance;
  int min_views = 0;
  std::optional<double> max_surface_motion;
  int max_iterations = 50;
  double inlier_fraction = 0.9;
  bool rigid = false;
  std::size_t coverage_samples = 200000;
  std::string json;
  std::string plot;
  std::string aligned_output;
};

struct PointsCommand {
  std::string cloud;
  std::string points;
  std::string transform;  // 4x4 Sim3, cloud -> reference (empty: identity)
  std::string poses;      // TUM poses in the reference frame, for the median depth
  std::optional<double> overlap_distance;
  std::string json;
};

struct ConsistencyCommand {
  std::string map;     // a qdslam map file saved by a run with densification
  std::string cloud;   // the run's dense cloud (needs the `keyframe` property)
  std::string config;  // the run's configuration (its densification settings); empty: the defaults
  double tolerance = 0.01;
  bool per_keyframe = false;
  std::string masks;  // optional folder of instrument masks, one per frame (255 = instrument)
  std::string json;
};

struct MasksCommand {
  std::string dataset;  // frames, any qdslam-run format
  std::string masks;    // true instrument masks, one per frame in frame order; empty: DATASET/masks if present
  std::string config;   // its preprocess settings; empty: the defaults
  int every = 1;
  int margin_px = 8;
  bool per_frame = false;
  std::string json;
};

// All print a summary on stdout and write the optional outputs. Errors are thrown (IoError naming
// the file; InputError/ConfigError with the inputs named by the caller's context).
void run_traj(const TrajCommand& c);
void run_cloud(const CloudCommand& c);
void run_points(const PointsCommand& c);
void run_consistency(const ConsistencyCommand& c);
void run_masks(const MasksCommand& c);

// A folder of per-frame masks (consistency --masks, masks --masks): its images in name order, one
// per frame of the recording, so a frame's index names its mask. InputError naming the folder
// when it holds none.
std::vector<std::filesystem::path> mask_files(const std::string& dir);

// A point cloud from a .ply or .pcd file (by extension, any case); IoError naming the file.
PointCloud load_cloud(const std::string& path);

// Pretty-printed JSON; IoError naming the file on failure.
void write_json_file(const std::string& path, const nlohmann::json& j);

}  // namespace qdslam
