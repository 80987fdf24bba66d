// Geometric verification that two keyframes show one place: descriptor matches under the same
// vocabulary node, a Sim3 between their landmarks by RANSAC, then a guided search that carries the
// candidate's neighbourhood into the keyframe. Loop closing compares two keyframes of one map;
// map merging a keyframe of the active map with one of an atlas map.
#pragma once

#include <atomic>
#include <functional>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "core/loop/loop_config.hpp"
#include "core/map/map.hpp"
#include "core/mapping/bundle_adjustment.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam {

// A keyframe's bag of words and its direct index (features per vocabulary node a few levels above
// the words), which the descriptor matching walks.
struct PlaceWords {
  BowVector bow;
  DirectIndex direct;
};
PlaceWords place_words(const Vocabulary& vocabulary, const FrameData& frame);

struct PlaceMatch {
  Sim3 S12;                         // candidate camera into the keyframe's camera
  std::vector<LandmarkId> matches;  // per keypoint of the keyframe: the candidate side's landmark (of cmap)
  int bow_matches = 0, inliers = 0, loop_matches = 0;
};

// Keyframe `kf` of `map` against keyframe `cand` of `cmap` (the same map for a loop). True when
// the Sim3 holds and the guided search finds config.min_loop_matches; `out` holds the counts
// either way.
bool match_place(const Map& map, KeyframeId kf, const PlaceWords& wk, const Map& cmap, KeyframeId cand,
                 const PlaceWords& wc, const LoopConfig& config, const PinholeCamera& camera, PlaceMatch& out);

// Fuses a verified place's matches into keyframe `kf`: per keypoint, matches[k] (the other
// side's landmark, kNoId for none) is kept and the keyframe's own landmark there, if any, is
// merged into it (`before_merge` is told which one goes first). Returns the matches fused.
int fuse_place_matches(Map& map, KeyframeId kf, const std::vector<LandmarkId>& matches,
                       const std::function<void(LandmarkId)>& before_merge = {});

// The bounded global bundle adjustment after a loop or a merge (none for 0 iterations; `stop` cuts
// it short). When it did not run to a result, every landmark's appearance is refreshed instead
// (the correction moved them).
BundleAdjustmentReport bounded_global_ba(Map& map, const PinholeCamera& camera, int iterations,
                                         const std::atomic<bool>* stop);

// The landmarks the keyframes observe, each once, in order of first sight.
std::vector<LandmarkId> landmarks_of(const Map& map, const std::vector<KeyframeId>& keyframes);

// The covisible keyframes of a place's candidate whose landmarks the guided search uses.
inline constexpr std::size_t kPlaceNeighbours = 10;

}  // namespace qdslam
