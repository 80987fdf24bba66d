// Map growing operations used by local mapping: epipolar matching and triangulation of new
// landmarks between two keyframes, fusion of duplicate landmarks by projection, and culling of
// redundant keyframes.
#pragma once

#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"
#include "core/mapping/mapping_config.hpp"

namespace qdslam {

// Matches the unmatched keypoints of keyframes a and b along epipolar lines, triangulates, checks depth,
// parallax, reprojection and scale consistency, and adds the survivors to the map. Returns the new ids.
std::vector<LandmarkId> triangulate_pair(Map& map, KeyframeId a, KeyframeId b, const PinholeCamera& camera,
                                         const MappingConfig& config);

// Projects the given landmarks into keyframe kf: where a keypoint matches, the landmark gains the
// observation or, if the keypoint already has a landmark, the two are merged. Returns the number fused.
int fuse_into_keyframe(Map& map, KeyframeId kf, const std::vector<LandmarkId>& landmarks, const PinholeCamera& camera);

// Erases the keyframes covisible with kf (never kf itself nor the map's first keyframe) whose
// landmarks are, in more than
// config.redundant_keyframe_ratio of cases, seen by 3 other keyframes at a pyramid level at most
// one coarser (ORB-SLAM's criterion). Returns the number erased.
int cull_redundant_keyframes(Map& map, KeyframeId kf, const MappingConfig& config);

}  // namespace qdslam
