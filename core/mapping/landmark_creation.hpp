// Map growing operations used by local mapping: epipolar matching and triangulation of new
// landmarks between two keyframes, and fusion of duplicate landmarks by projection.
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

}  // namespace qdslam
