// The three modes of qdslam-densify: one stereo pair, a saved SLAM map, and a comparison of
// plugin configurations on the same map.
#pragma once

#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/pipeline/system_config.hpp"

namespace qdslam::densify_tool {

struct PairOptions {
  std::string left, right, calib_left, calib_right, pose, hamlyn, output, config, json;
  double median_depth = 0.0;  // 0 = from sparse ORB matches of the pair
  bool no_postprocess = false;
  bool use_mask = false;  // restrict to the Hamlyn folder's mask (a region of interest)
};

struct MapOptions {
  std::string map, output, config, json;
  bool no_postprocess = false;
};

struct CompareOptions {
  std::string map, reference, groundtruth, transform, output_dir, json;
  std::vector<std::string> configs;
  std::string align = "icp";
  int min_views = 2;
  double coverage_distance = 0.0;  // mesh units; 0 = qdslam-eval's default (1 % of the mesh box diagonal)
};

int run_pair(const PairOptions& opt);
int run_map(const MapOptions& opt);
int run_compare(const CompareOptions& opt);

// Writes a cloud as PLY or PCD by the file's extension (.ply, .pcd); IoError for any other.
void write_cloud(const std::string& path, const PointCloud& cloud);
// The config file, or the defaults when `path` is empty.
SystemConfig load_config_or_default(const std::string& path);

}  // namespace qdslam::densify_tool
