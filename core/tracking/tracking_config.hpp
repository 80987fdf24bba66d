// Tracking parameters: two-view initialisation, frame-to-map tracking, keyframe decision, relocalisation.
#pragma once

#include <string>

#include "core/base/config.hpp"

namespace qdslam {

struct TrackingConfig {
  // Initialisation.
  int init_min_matches = 100;           // matches reference -> current before trying a model
  double init_min_parallax_deg = 1.0;   // median parallax of the triangulated points
  int init_min_points = 60;             // triangulated points the chosen solution must have
  int init_max_reference_age = 30;      // frames before the reference is replaced when nothing succeeds
  double init_search_radius_px = 100.0; // matching window around the reference position
  // Frame-to-frame and local-map tracking.
  double search_radius_px = 15.0;       // projection-guided window (scaled by the keypoint level)
  int min_tracked = 30;                 // inlier matches after local-map tracking, else LOST
  int local_keyframes = 20;             // covisible keyframes whose landmarks form the local map
  // Keyframe decision (ORB-SLAM-like).
  int keyframe_max_gap = 20;            // frames: insert at least this often while tracking
  // Insert once the baseline to the reference keyframe exceeds this x its median depth (0 = off):
  // 0.02 is ~1.1 degrees of parallax at that depth, what a new landmark needs (mapping's
  // min_parallax_deg 1). Without it a slow, steady motion that keeps tracking comfortable waits
  // for keyframe_max_gap, and the map grows only in large steps.
  double keyframe_max_baseline_ratio = 0.02;
  int keyframe_min_gap = 2;             // frames since the last keyframe before another may be inserted:
                                        // ORB-SLAM's "mapping is idle" as a rate, deterministic in sequential mode
  double keyframe_tracked_ratio = 0.9;  // insert when tracked < ratio x landmarks of the reference keyframe
  // At this many tracked landmarks tracking is comfortable (0 = never): a keyframe is then asked
  // for only when tracked < keyframe_lost_ratio x the most a frame tracked since the last request,
  // or every keyframe_max_gap frames (docs/slam.md, "Keyframes").
  int keyframe_comfort_tracked = 400;
  double keyframe_lost_ratio = 0.7;
  int keyframe_min_tracked = 15;
  // Relocalisation.
  int reloc_candidates = 5;             // keyframes tried per lost frame
  int reloc_min_inliers = 30;
  // Lost this long (s, by frame timestamps): start a new map instead of waiting (the lost map joins
  // the atlas, docs/slam.md "Multiple maps"); while the new map initialises, every frame still
  // tries to relocalise in the lost one. -1: stay lost and relocalise only.
  double new_map_after_s = 1.0;
  // Relocalisation ranks keyframes by bag-of-words similarity with this vocabulary: "shipped" (the
  // project's config/orb_vocabulary.qdvoc, installed or in the source tree) or a .qdvoc file
  // (docs/place_recognition.md); empty: by thumbnail similarity, which a rolled camera defeats.
  std::string vocabulary = "shipped";
  unsigned ransac_seed = 42;            // deterministic RANSAC
  bool localization_only = false;       // track against the map without adding keyframes

  template <class V>
  void visit(V& v) {
    v("init_min_matches", init_min_matches, "matches needed to attempt two-view initialisation", in_range(8, 5000));
    v("init_min_parallax_deg", init_min_parallax_deg, "median parallax required to accept an initial map (deg)",
      in_range(0.0, 30.0));
    v("init_min_points", init_min_points, "triangulated points required to accept an initial map", in_range(8, 5000));
    v("init_max_reference_age", init_max_reference_age, "frames before the initialisation reference is replaced",
      in_range(1, 10000));
    v("init_search_radius_px", init_search_radius_px, "initialisation matching window (px)", in_range(5.0, 1000.0));
    v("search_radius_px", search_radius_px, "projection-guided search radius (px at level 0)", in_range(1.0, 200.0));
    v("min_tracked", min_tracked, "inliers below which tracking is LOST", in_range(6, 1000));
    v("local_keyframes", local_keyframes, "covisible keyframes forming the local map", in_range(1, 200));
    v("keyframe_max_gap", keyframe_max_gap, "insert a keyframe at least every N frames", in_range(1, 1000));
    v("keyframe_max_baseline_ratio", keyframe_max_baseline_ratio,
      "insert a keyframe once the baseline to the reference keyframe exceeds this x its median depth (0 = off)",
      in_range(0.0, 1.0));
    v("keyframe_min_gap", keyframe_min_gap, "frames between keyframes at least", in_range(0, 1000));
    v("keyframe_tracked_ratio", keyframe_tracked_ratio,
      "insert a keyframe when tracked landmarks fall below this fraction of the reference keyframe's",
      in_range(0.1, 1.0));
    v("keyframe_comfort_tracked", keyframe_comfort_tracked,
      "tracked landmarks at which keyframes follow keyframe_lost_ratio instead of the reference's ratio and the "
      "baseline (0 = never)",
      in_range(0, 100000));
    v("keyframe_lost_ratio", keyframe_lost_ratio,
      "while comfortable, insert a keyframe when tracked landmarks fall below this fraction of the most tracked "
      "since the last one",
      in_range(0.1, 1.0));
    v("keyframe_min_tracked", keyframe_min_tracked, "tracked landmarks a new keyframe needs", in_range(6, 1000));
    v("reloc_candidates", reloc_candidates, "keyframes tried by relocalisation per frame", in_range(1, 100));
    v("reloc_min_inliers", reloc_min_inliers, "PnP inliers needed to relocalise", in_range(6, 1000));
    v("new_map_after_s", new_map_after_s,
      "seconds lost before a new map is started (the lost one is kept and merged when recognised); -1 = never",
      in_range(-1.0, 1e6));
    v("vocabulary", vocabulary,
      "bag-of-words vocabulary relocalisation ranks keyframes with: shipped, a .qdvoc file, or empty (thumbnail "
      "similarity)");
    v("ransac_seed", ransac_seed, "seed of every RANSAC in tracking (determinism)");
    v("localization_only", localization_only, "track a loaded map without adding keyframes");
  }
};

}  // namespace qdslam
