// Messages from tracking to local mapping (immutable once sent, DESIGN.md rule 3).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "core/map/map.hpp"

namespace qdslam {

// A map of at most this many keyframes is young: losing it starts over (it is not kept in the
// atlas, and tracking does not relocalise against it).
inline constexpr std::size_t kYoungMapKeyframes = 5;

// A new keyframe: the frame, its tracked pose and the landmark matched at each keypoint.
struct KeyframeRequest {
  std::uint64_t map_id = 0;  // the map the landmark ids belong to (a request for another is dropped)
  FrameDataPtr frame;
  SE3d T_w_c = SE3d::Identity();
  std::vector<LandmarkId> landmarks;
  // Tracking statistics since the last request: (landmark, times predicted visible, times matched).
  std::vector<std::tuple<LandmarkId, int, int>> visibility;
};

// Two-view initialisation built a fresh map (two keyframes, their landmarks, bundle adjusted);
// ownership passes to local mapping, which makes it the active map (the one it had joins the atlas
// unless it is young).
struct InitialMapRequest {
  std::shared_ptr<Map> map;
};

// Tracking lost a young map and starts over.
struct ResetRequest {
  std::string reason;
};

// Tracking relocalised in a map of the atlas that is not the active one (it had started a new map
// that did not initialise yet): that map becomes the active one again.
struct SwitchMapRequest {
  std::uint64_t map_id = 0;
};

// Nothing to map: the mapping stage's own work between requests runs (a finished background
// global BA is applied before the final map is read), and the map's snapshot is published again.
struct MaintenanceRequest {};

using MappingRequest =
    std::variant<InitialMapRequest, KeyframeRequest, ResetRequest, SwitchMapRequest, MaintenanceRequest>;

}  // namespace qdslam
