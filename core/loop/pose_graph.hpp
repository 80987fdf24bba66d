// Pose-graph optimisation over Sim3 keyframe poses: what loop closing runs after it has corrected
// the loop's neighbourhood, so that the drift is spread along the whole trajectory instead of
// leaving a jump where the loop joined. Each edge holds a relative similarity measured before
// the optimisation; the result is the set of absolute poses that agrees best with all of them.
#pragma once

#include <set>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/geometry/pose.hpp"
#include "core/map/frame_data.hpp"

namespace qdslam {

struct PoseGraphEdge {
  KeyframeId i = kNoId, j = kNoId;
  Sim3 S_ij;  // measured S_i_w * S_j_w^-1: camera j's coordinates into camera i's
};

struct PoseGraphReport {
  int vertices = 0, edges = 0, iterations = 0;
  double initial_cost = 0, final_cost = 0;
  bool ok = false;
  std::string message;
};

// Optimises S_c_w (world into camera, per keyframe) over the edges; vertices in `fixed` (at least
// one) keep their value. Residual per edge: log scale, rotation angle-axis and translation of
// S_ij^-1 * S_i_w * S_j_w^-1, unit weights. Edges naming a missing vertex are ignored.
PoseGraphReport optimise_pose_graph(std::unordered_map<KeyframeId, Sim3>& S_c_w,
                                    const std::vector<PoseGraphEdge>& edges, const std::set<KeyframeId>& fixed,
                                    int iterations);

}  // namespace qdslam
