// Matching landmarks to a frame's keypoints: by projection with a pose estimate (guided, windowed),
// and by descriptor against a keyframe (when there is no usable pose prediction).
#pragma once

#include <vector>

#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"

namespace qdslam {

struct SearchCandidate {
  const MapSnapshot::LandmarkView* landmark = nullptr;
  int level_hint = -1;  // pyramid level it was last seen at (-1: predict from distance)
};

struct ProjectionSearchOptions {
  double radius_px = 15.0;     // at level 0; scaled by the level
  int max_distance = 80;       // Hamming, of 256
  double ratio = 0.8;          // best vs second best at the same level
  bool view_checks = true;     // distance range and viewing angle of the landmark
};

// For each candidate projecting into the frame, the best unmatched keypoint within the window; a keypoint
// claimed by two landmarks goes to the closer descriptor. `matches` is per keypoint (kNoId = free) and is
// extended in place. Returns the number of new matches. `in_image` (optional): per candidate, 1 when
// it projects into the image. The candidates are searched in parallel (TBB), with the result of one
// loop over them in order; `other_threads_ms` (optional) is increased by the CPU time that took on
// other threads than the caller's.
int search_by_projection(const FrameData& frame, const PinholeCamera& camera, const SE3d& T_c_w,
                         const std::vector<SearchCandidate>& candidates, const ProjectionSearchOptions& options,
                         std::vector<LandmarkId>& matches, std::vector<char>* in_image = nullptr,
                         double* other_threads_ms = nullptr);

// Brute-force descriptor matching of the frame against the keypoints of a keyframe that have landmarks.
// Returns per frame keypoint the landmark id (kNoId where unmatched) and the number of matches.
int search_keyframe(const FrameData& frame, const MapSnapshot::KeyframeView& keyframe, const MapSnapshot& map,
                    double ratio, std::vector<LandmarkId>& matches);

}  // namespace qdslam
