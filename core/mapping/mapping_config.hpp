// Local mapping parameters (ORB-SLAM's monocular choices unless noted).
#pragma once

#include <string>

#include "core/base/config.hpp"

namespace qdslam {

// Self-calibration (core/mapping/self_calibration.hpp): which intrinsics a map may refine, and how
// sure it must be of each.
struct SelfCalibrationConfig {
  bool focal = true;             // fx and fy, their ratio kept
  bool principal_point = false;  // cx, cy: weakly constrained by a sweep; off unless it is known to be far off
  bool k1 = true;                // radial distortion
  bool k2 = false;
  // A parameter is refined only when its standard deviation at the solution is at most this:
  double max_focal_sigma = 0.005;             // relative to the focal length
  double max_principal_point_sigma_px = 2.0;  // pixels
  double max_distortion_sigma = 0.01;         // k1, k2 (unitless)
  // ... and only when it differs from the given value by more than this many standard deviations:
  // a calibration the map does not contradict is kept as it is. The deviation covers the noise of
  // the keypoints, not the map's systematic errors (an exactly calibrated synthetic sweep's focal
  // length comes out a few deviations off; docs/slam.md "Self-calibration"), hence 5.
  double min_significance = 5.0;
  int min_keyframes = 10;  // fewer: nothing is estimated
  int max_passes = 4;      // qdslam-run: SLAM passes, each on the previous estimate
  // qdslam-run stops re-estimating when a pass changes the focal length by less than this
  // fraction and k1, k2 by less than max_distortion_change.
  double min_focal_change = 0.01;
  double max_distortion_change = 0.005;
  int iterations = 50;  // Levenberg-Marquardt iterations of the bundle adjustment

  template <class V>
  void visit(V& v) {
    v("focal", focal, "estimate the focal length (fx and fy, ratio kept)");
    v("principal_point", principal_point, "estimate the principal point");
    v("k1", k1, "estimate the radial distortion k1");
    v("k2", k2, "estimate the radial distortion k2");
    v("max_focal_sigma", max_focal_sigma, "largest standard deviation of a refined focal length (fraction of it)",
      in_range(1e-5, 0.5));
    v("max_principal_point_sigma_px", max_principal_point_sigma_px,
      "largest standard deviation of a refined principal point (px)", in_range(0.01, 100.0));
    v("max_distortion_sigma", max_distortion_sigma, "largest standard deviation of a refined k1 or k2",
      in_range(1e-5, 1.0));
    v("min_significance", min_significance,
      "standard deviations by which an estimate must differ from the given value to replace it", in_range(0.0, 100.0));
    v("min_keyframes", min_keyframes, "keyframes a map needs before intrinsics are estimated from it",
      in_range(3, 100000));
    v("max_passes", max_passes, "qdslam-run --refine-calibration: SLAM passes at most", in_range(1, 20));
    v("min_focal_change", min_focal_change, "a pass changing the focal length less than this fraction ends the passes",
      in_range(0.0, 0.5));
    v("max_distortion_change", max_distortion_change, "... and k1, k2 less than this", in_range(0.0, 1.0));
    v("iterations", iterations, "bundle adjustment iterations of an estimate", in_range(1, 1000));
  }
};

struct MappingConfig {
  int triangulation_neighbours = 15;     // covisible keyframes searched for new landmarks
  int fusion_neighbours = 15;            // keyframes whose landmarks are fused with the new keyframe's
  double min_baseline_ratio = 0.01;      // baseline / median depth below which a pair is not triangulated
  double min_parallax_deg = 1.0;         // of a new landmark's two rays
  int max_descriptor_distance = 50;      // Hamming, new landmark matching
  double triangulation_ratio = 0.6;      // best / second-best distance along the epipolar line
  int ba_iterations = 10;                // local bundle adjustment
  int ba_window_keyframes = 20;          // covisible keyframes optimised with a new one (0 = all)
  int ba_window_min_weight = 15;         // shared landmarks for a keyframe to join the window (ORB-SLAM's 15)
  // Local BA stops once an accepted step lowers the cost by less than this fraction of it. Ceres'
  // default (1e-6) spends iterations on the last sliver of a decrease that the next keyframe's BA,
  // over nearly the same window, goes on with anyway (docs/slam.md, "Local mapping").
  double ba_function_tolerance = 1e-4;
  // "schur": our Levenberg-Marquardt with the points eliminated (core/mapping/schur_solver.hpp);
  // "ceres": Ceres' DENSE_SCHUR, the reference it replaced (docs/slam.md, "Local mapping").
  std::string ba_solver = "schur";
  double culling_min_found_ratio = 0.25; // recent landmarks found less often than this are dropped
  double redundant_keyframe_ratio = 0.9; // a keyframe whose landmarks are this often seen elsewhere is culled
  // Keyframe requests waiting for local mapping (threaded mode). 1: tracking asks for a keyframe
  // only while none is waiting, so every local BA runs to the end (ORB-SLAM's "accepts keyframes");
  // a longer queue fills at 30 fps, queued keyframes are inserted against a map without the
  // previous one's landmarks and the backlog cuts BA short (docs/slam.md, "Threaded mode").
  int queue_capacity = 1;
  // Nice increment of local mapping's thread in threaded runs: above 0, tracking gets the cores
  // first when densification keeps both busy, which lowers its p99 on 1280x720 sweeps; on the real
  // 1920x1080 sinus sequence it brought tracking nothing and left mapping behind more often, hence
  // 0 by default (docs/server.md).
  int thread_nice = 0;
  // Inactive maps the atlas keeps (maps tracking lost and left, waiting to be recognised and
  // merged); the oldest goes when one more joins. 0: a new map replaces the lost one.
  int atlas_maps = 8;
  SelfCalibrationConfig self_calibration;

  template <class V>
  void visit(V& v) {
    v("triangulation_neighbours", triangulation_neighbours, "covisible keyframes used to triangulate new landmarks",
      in_range(1, 100));
    v("fusion_neighbours", fusion_neighbours, "keyframes whose landmarks are fused with a new keyframe's",
      in_range(1, 100));
    v("min_baseline_ratio", min_baseline_ratio, "minimum baseline / median depth of a triangulation pair",
      in_range(0.0, 1.0));
    v("min_parallax_deg", min_parallax_deg, "minimum parallax of a new landmark (deg)", in_range(0.0, 45.0));
    v("max_descriptor_distance", max_descriptor_distance, "Hamming distance for new landmark matches",
      in_range(1, 256));
    v("triangulation_ratio", triangulation_ratio, "best / second-best Hamming distance of a new landmark match",
      in_range(0.1, 1.0));
    v("ba_iterations", ba_iterations, "local bundle adjustment iterations (0 = off)", in_range(0, 200));
    v("ba_window_keyframes", ba_window_keyframes, "covisible keyframes optimised by local BA (0 = all)",
      in_range(0, 1000));
    v("ba_window_min_weight", ba_window_min_weight, "shared landmarks for a keyframe to join the local BA window",
      in_range(1, 10000));
    v("ba_function_tolerance", ba_function_tolerance,
      "local bundle adjustment stops once a step lowers the cost by less than this fraction of it (Ceres' default: "
      "1e-6)",
      in_range(0.0, 0.1));
    v("ba_solver", ba_solver, "local bundle adjustment solver", OneOf{"schur", "ceres"});
    v("culling_min_found_ratio", culling_min_found_ratio, "found / visible ratio below which recent landmarks go",
      in_range(0.0, 1.0));
    v("redundant_keyframe_ratio", redundant_keyframe_ratio,
      "fraction of a keyframe's landmarks seen by 3 others that makes it redundant (1 = never cull)",
      in_range(0.5, 1.0));
    v("queue_capacity", queue_capacity, "keyframe requests queued for local mapping", in_range(1, 64));
    v("thread_nice", thread_nice,
      "nice increment of the local mapping thread in threaded runs (0 = tracking's priority; higher: tracking gets "
      "the cores first when they are short)",
      in_range(0, 19));
    v("atlas_maps", atlas_maps, "inactive maps kept for merging when tracking starts a new one", in_range(0, 1000));
    v.section("self_calibration", self_calibration);
  }
};

}  // namespace qdslam
