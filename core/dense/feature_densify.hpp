// Feature-based densification (§II-D): the keypoints of the reference keyframe that are not map
// points yet are matched along their epipolar segments in the other keyframe, and the sparse map
// points both keyframes see become seeds directly. Both give the seeds of propagation (§II-E).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

#include "core/dense/pair_context.hpp"

namespace qdslam {

// A match is ambiguous when 1 - second_score < (1 - best) / kAmbiguityRatio, i.e. the runner-up's
// distance from a perfect score is not clearly larger than the winner's (a ratio test on 1 - NCC).
inline constexpr double kAmbiguityRatio = 0.8;

// Exhaustive epipolar search for each keypoint (rounded to its pixel): depths in
// [depth_min_factor, depth_max_factor] x median depth, the segment extended by epipolar_band_px
// at both ends; best candidate by PairMatcher::best_of, then tau, ambiguity and finish_match().
std::vector<PixelMatch> densify_features(const PairContext& ctx, const std::vector<cv::KeyPoint>& keypoints,
                                         RejectCounts& counts);

// Known points (first-camera coordinates) projected into both images; the second-image position
// is refined to the best score in a 5 x 5 window around the projection (map points are not
// exact), then tau and finish_match() apply.
std::vector<PixelMatch> seeds_from_points(const PairContext& ctx, const std::vector<Eigen::Vector3d>& points_first,
                                          RejectCounts& counts);

}  // namespace qdslam
