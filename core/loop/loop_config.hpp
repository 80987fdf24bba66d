// Loop closing parameters: place-recognition candidates, their geometric verification (Sim3),
// the pose-graph optimisation and the global bundle adjustment that follow a closed loop; merging
// the atlas's maps, which recognises and verifies places the same way.
#pragma once

#include "core/base/config.hpp"

namespace qdslam {

struct LoopConfig {
  bool enabled = true;
  // A keyframe is only compared with keyframes at least this many keyframe ids older, and with none
  // that shares `exclude_covisible_weight` landmarks with it: those are the same place already.
  int min_keyframe_gap = 20;
  int exclude_covisible_weight = 15;
  int min_map_keyframes = 12;             // below this a map has no loop worth closing
  int candidates = 3;                     // best place-recognition candidates verified per keyframe
  int min_bow_matches = 20;               // descriptor matches with a candidate before a Sim3 is tried
  int ransac_iterations = 200;            // Sim3 hypotheses per candidate
  int min_sim3_inliers = 20;              // of the matched landmark pairs
  int min_loop_matches = 40;              // after the guided search in the candidate's neighbourhood
  int pose_graph_iterations = 20;         // Levenberg-Marquardt iterations over the essential graph
  int pose_graph_covisibility = 100;      // covisibility edges in the essential graph need this weight
  int global_ba_iterations = 30;          // after the pose graph (0 = off)
  // Threaded runs: that global BA runs on a copy of the map on a thread of its own (niced by
  // global_ba_nice) while local mapping goes on, and its correction is applied between mapping
  // requests (core/loop/global_ba_stage.hpp). Off, or in sequential runs: on the mapping thread,
  // cut short when a keyframe request waits (docs/slam.md, "Loop closing").
  bool background_global_ba = true;
  int global_ba_nice = 10;
  unsigned ransac_seed = 7;               // deterministic RANSAC
  // Search the atlas's inactive maps for each new keyframe's place and merge the one that holds
  // it into the active map (core/loop/map_merger.hpp); the verification uses the thresholds above.
  bool merge_maps = true;

  template <class V>
  void visit(V& v) {
    v("enabled", enabled, "detect and close loops (place recognition with tracking.vocabulary)");
    v("min_keyframe_gap", min_keyframe_gap, "keyframe ids between a keyframe and a loop candidate at least",
      in_range(1, 100000));
    v("exclude_covisible_weight", exclude_covisible_weight,
      "keyframes sharing this many landmarks with the new one are not loop candidates", in_range(1, 10000));
    v("min_map_keyframes", min_map_keyframes, "keyframes a map needs before loops are searched", in_range(3, 100000));
    v("candidates", candidates, "place-recognition candidates verified per keyframe", in_range(1, 50));
    v("min_bow_matches", min_bow_matches, "descriptor matches with a candidate before a Sim3 is estimated",
      in_range(3, 10000));
    v("ransac_iterations", ransac_iterations, "Sim3 RANSAC hypotheses per candidate", in_range(1, 100000));
    v("min_sim3_inliers", min_sim3_inliers, "inliers a Sim3 hypothesis needs", in_range(3, 10000));
    v("min_loop_matches", min_loop_matches, "landmark matches a verified loop needs after the guided search",
      in_range(3, 10000));
    v("pose_graph_iterations", pose_graph_iterations, "essential-graph optimisation iterations", in_range(0, 1000));
    v("pose_graph_covisibility", pose_graph_covisibility,
      "shared landmarks for a covisibility edge to join the essential graph", in_range(1, 100000));
    v("global_ba_iterations", global_ba_iterations, "global bundle adjustment iterations after a loop (0 = off)",
      in_range(0, 1000));
    v("background_global_ba", background_global_ba,
      "threaded runs: the global BA after a loop or a merge runs in the background on a copy of the map");
    v("global_ba_nice", global_ba_nice, "nice increment of the background global BA's thread", in_range(0, 19));
    v("ransac_seed", ransac_seed, "seed of the Sim3 RANSAC (determinism)");
    v("merge_maps", merge_maps, "merge an inactive map of the atlas into the active one when its place is recognised");
  }
};

}  // namespace qdslam
