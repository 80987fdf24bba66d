// Messages from tracking to local mapping (immutable once sent, DESIGN.md rule 3).
#pragma once

#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "core/map/map.hpp"

namespace qdslam {

// A new keyframe: the frame, its tracked pose and the landmark matched at each keypoint.
struct KeyframeRequest {
  FrameDataPtr frame;
  SE3d T_w_c = SE3d::Identity();
  std::vector<LandmarkId> landmarks;
  // Tracking statistics since the last request: (landmark, times predicted visible, times matched).
  std::vector<std::tuple<LandmarkId, int, int>> visibility;
};

// Two-view initialisation built a fresh map (two keyframes, their landmarks, bundle adjusted);
// ownership passes to local mapping, which replaces whatever map it had.
struct InitialMapRequest {
  std::shared_ptr<Map> map;
};

// Tracking lost a young map and starts over.
struct ResetRequest {
  std::string reason;
};

using MappingRequest = std::variant<InitialMapRequest, KeyframeRequest, ResetRequest>;

}  // namespace qdslam
