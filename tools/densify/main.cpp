// qdslam-densify: quasi-dense reconstruction without a SLAM run.
//   pair    — two images, their calibrations and the relative pose -> a cloud in left-camera coordinates
//   map     — a saved SLAM map (keyframes + images) -> the dense cloud in map coordinates
//   compare — several plugin configurations on the same map -> a table of accuracy and time
#include <CLI/CLI.hpp>
#include <iostream>
#include <opencv2/core.hpp>

#include "core/base/error.hpp"
#include "core/base/malloc_tuning.hpp"
#include "densify_modes.hpp"

using namespace qdslam::densify_tool;

int main(int argc, char** argv) {
  qdslam::keep_freed_memory_for_reuse();  // per-pair buffers are reused, not faulted in again
  CLI::App app{"Quasi-dense reconstruction of a stereo pair or a saved SLAM map, and plugin comparisons"};
  app.require_subcommand(1);

  PairOptions pair;
  auto* p = app.add_subcommand("pair", "densify one (unrectified, possibly distorted) image pair");
  p->add_option("--left", pair.left, "left image");
  p->add_option("--right", pair.right, "right image");
  p->add_option("--calib-left", pair.calib_left, "left calibration (OpenCV YAML/XML or ROS camera_info YAML)");
  p->add_option("--calib-right", pair.calib_right, "right calibration");
  p->add_option("--pose", pair.pose, "T_r_l: 4x4 text, maps left-camera points to right-camera points");
  p->add_option("--hamlyn", pair.hamlyn, "instead of the five above: a folder in the Hamlyn layout");
  p->add_option("--output", pair.output, "output cloud (.ply or .pcd), left-camera coordinates")->required();
  p->add_option("--config", pair.config, "YAML config (densify, postprocess, features, preprocess sections)");
  p->add_option("--median-depth", pair.median_depth, "scene depth to search around (default: from ORB matches)")
      ->check(CLI::NonNegativeNumber);
  p->add_flag("--use-mask", pair.use_mask, "with --hamlyn: only match inside the folder's mask image");
  p->add_flag("--no-postprocess", pair.no_postprocess, "write the matched points without outlier removal / denoising");
  p->add_option("--json", pair.json, "write statistics as JSON to this file");

  MapOptions map;
  auto* m = app.add_subcommand("map", "densify a saved SLAM map (qdslam-run's map.qdmap)");
  m->add_option("--map", map.map, "map file")->required();
  m->add_option("--output", map.output, "output cloud (.ply or .pcd), map coordinates")->required();
  m->add_option("--config", map.config, "YAML config");
  m->add_flag("--no-postprocess", map.no_postprocess, "skip outlier removal / denoising");
  m->add_option("--json", map.json, "write statistics as JSON to this file");

  CompareOptions cmp;
  auto* c = app.add_subcommand("compare", "run several configurations on one map; accuracy and time per configuration");
  c->add_option("--map", cmp.map, "map file")->required();
  c->add_option("--reference", cmp.reference, "ground-truth surface mesh (PLY), e.g. the synthetic surface.ply")->required();
  c->add_option("--config", cmp.configs, "a YAML config per configuration (repeat); 'default' = built-in defaults")
      ->required();
  c->add_option("--groundtruth", cmp.groundtruth,
                "TUM ground-truth trajectory: aligns the map to the mesh by the keyframe poses (Sim3)");
  c->add_option("--transform", cmp.transform, "4x4 map->mesh transform instead of --groundtruth");
  c->add_option("--align", cmp.align, "refinement after the initial alignment")->check(CLI::IsMember({"icp", "none"}));
  c->add_option("--min-views", cmp.min_views, "coverage counts mesh triangles seen by at least this many frames");
  c->add_option("--coverage-distance", cmp.coverage_distance,
                "a surface point counts as covered within this distance of the cloud (mesh units; default 1 % of the "
                "mesh box diagonal; qdslam-bench-dense uses 1 % of the median scene depth)")
      ->check(CLI::PositiveNumber);
  c->add_option("--output-dir", cmp.output_dir, "also write each configuration's cloud here");
  c->add_option("--json", cmp.json, "write the table as JSON to this file");

  CLI11_PARSE(app, argc, argv);
  try {
    if (*p) {
      const bool files = !pair.left.empty() || !pair.right.empty() || !pair.calib_left.empty() ||
                         !pair.calib_right.empty() || !pair.pose.empty();
      if (pair.hamlyn.empty() == !files || (files && (pair.left.empty() || pair.right.empty() || pair.calib_left.empty() ||
                                                      pair.calib_right.empty() || pair.pose.empty()))) {
        std::cerr << "qdslam-densify pair: give either --hamlyn DIR or all of --left --right --calib-left "
                     "--calib-right --pose\n";
        return 1;
      }
      return run_pair(pair);
    }
    if (*m) return run_map(map);
    return run_compare(cmp);
  } catch (const qdslam::Error& e) {
    std::cerr << "qdslam-densify: " << e.what() << "\n";
    return 1;
  } catch (const cv::Exception& e) {
    std::cerr << "qdslam-densify: OpenCV error: " << e.what() << "\n";
    return 1;
  }
}
