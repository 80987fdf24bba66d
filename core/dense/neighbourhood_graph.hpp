// The keyframe neighbourhood graph G (§II-C): which keyframe pairs are densified. An edge (i, j)
// needs a stereo baseline alpha = ||c_i - c_j|| / median depth of i's map points within
// [alpha_min, alpha_max] (enough parallax to triangulate, not so far apart that the views stop
// overlapping), and overlapping views. Each keyframe keeps its best max_neighbours candidates
// (alpha closest to the middle of the range, similar viewing direction), so G has
// O(#keyframes) edges; an edge chosen by both ends is kept once.
//
// With DensifyConfig::reference_spacing s > 0 the graph is built over a subset of the keyframes:
// in id order, a keyframe joins unless an earlier member lies within s x its median depth and
// within kSpacingAxisDeg of its viewing direction. Tracking takes keyframes for tracking's sake;
// a sweep at 1280x720 takes ten a second, a few tenths of a percent of the depth apart, each
// seeing nearly the whole view of the one before. Densifying each of them costs a pair apiece for
// points that fusion merges into the same voxels.
#pragma once

#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/dense/dense_config.hpp"
#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"

namespace qdslam {

struct GraphKeyframe {
  KeyframeId id = kNoId;
  SE3d T_w_c = SE3d::Identity();
  double median_depth = 0.0;  // of the map points it sees; <= 0 or non-finite = unknown
};

struct GraphEdge {
  KeyframeId first = kNoId;   // the reference keyframe of the pair (the lower id)
  KeyframeId second = kNoId;
  double alpha = 0.0;         // baseline / median depth of `first`
  double cost = 0.0;          // ranking cost, lower is better
};

struct GraphRejection {
  KeyframeId keyframe = kNoId;
  std::string reason;
};

struct NeighbourhoodGraph {
  std::vector<GraphEdge> edges;          // sorted by (first, second), no duplicates
  std::vector<GraphRejection> rejected;  // keyframes that got no edge, and why
};

// Weight of the viewing-direction term in the ranking cost: cost = |alpha - mid| / half-range +
// kAxisWeight * (1 - cos(angle between the optical axes)).
inline constexpr double kAxisWeight = 2.0;
// Optical axes further apart than this never pair: the windows would no longer correlate.
inline constexpr double kMaxAxisAngleDeg = 45.0;
// reference_spacing: a keyframe turned further than this from every near member still joins.
inline constexpr double kSpacingAxisDeg = 10.0;

NeighbourhoodGraph build_neighbourhood_graph(std::span<const GraphKeyframe> keyframes, const DensifyConfig& config,
                                             const PinholeCamera& camera);

// The graph of a snapshot's keyframes with their median depths.
NeighbourhoodGraph build_neighbourhood_graph(const MapSnapshot& snapshot, const DensifyConfig& config,
                                             const PinholeCamera& camera);

}  // namespace qdslam
