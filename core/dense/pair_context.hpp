// What the matching stages of one keyframe pair share: the geometry, the prepared matcher, the
// limits derived from the config, and the final test every match passes before it is kept
// (sub-pixel refinement, triangulation, depth / parallax / reprojection checks).
#pragma once

#include <cstddef>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "core/dense/dense_config.hpp"
#include "core/dense/dense_types.hpp"
#include "core/dense/epipolar.hpp"
#include "core/dense/plugin_api.hpp"
#include "core/dense/window_texture.hpp"

namespace qdslam {

// Why candidate matches were dropped; reported in a pair's reason when nothing survives.
struct RejectCounts {
  std::size_t tried = 0;
  std::size_t no_candidate = 0;  // segment outside the image, or no scorable window
  std::size_t low_score = 0;     // best score below tau
  std::size_t ambiguous = 0;     // runner-up too close to the best
  std::size_t no_peak = 0;       // not a local maximum of the scores, or on the rim of the scorable area
  std::size_t textureless = 0;   // the window cannot pin the match along the epipolar line
  std::size_t depth = 0;         // behind a camera / outside the plausible depth range
  std::size_t parallax = 0;      // outside [parallax_min_deg, parallax_max_deg]
  std::size_t reprojection = 0;  // too far from the epipolar line
  std::size_t accepted = 0;

  void add(const RejectCounts& o);
  std::string summary() const;
};

// Triangulated points may lie this factor beyond the feature search's depth range: propagation
// follows the surface, which may leave [depth_min_factor, depth_max_factor] x median depth.
inline constexpr double kDepthSlack = 1.5;

// The depth range a triangulated point of a pair with this median depth must fall in: the search
// segment widened by kDepthSlack both ways.
struct DepthRange {
  double lo = 0.0, hi = 0.0;
};
inline DepthRange triangulation_depth_range(const DensifyConfig& config, double median_depth) {
  return {config.depth_min_factor * median_depth / kDepthSlack, config.depth_max_factor * median_depth * kDepthSlack};
}

struct PairContext {
  PairContext(const PairGeometry& geometry, const PairMatcher& matcher, const DensifyConfig& config,
              double median_depth, const cv::Mat& valid_first, const cv::Mat& valid_second,
              const WindowTexture* texture = nullptr);

  const PairGeometry& geometry;
  const PairMatcher& matcher;
  const DensifyConfig& config;
  double median_depth;
  // Depth range a triangulated point must fall in (triangulation_depth_range()): propagation may
  // legitimately leave the feature search range.
  DepthRange depth_range;
  int border;  // window / 2: no window may leave the image
  const cv::Mat& valid_first;
  const cv::Mat& valid_second;
  const WindowTexture* texture;  // of the first image; null = no texture check

  // False when the window at first pixel (x, y) predicts a disparity error above
  // config.max_disparity_std_px along `direction`.
  bool textured(int x, int y, const Eigen::Vector2d& direction) const {
    return !texture || texture->disparity_std(x, y, direction) <= config.max_disparity_std_px;
  }
  bool usable_first(int x, int y) const;
  bool usable_second(int x, int y) const;
};

// A match's standard deviation along the epipolar line (px), the same for every match: the depth's
// sigma is this times the pair's depth per pixel (Triangulated::depth_per_px), so it carries the
// geometry (baseline, parallax, depth), and fusion scales it by the noise each keyframe shows.
// Not per match: the texture's noise-predicted disparity error (WindowTexture::disparity_std) in
// quadrature with this floor widens the bound in low texture, where the errors are largest and
// least Gaussian (docs/dense.md, "Uncertainty-driven fusion").
inline constexpr double kMatchSigmaPx = 0.05;

// Matches further from the epipolar line than this (px) are rejected: with exact poses the true
// match is on it, the slack covers the rounding of integer candidates and the pose error of a
// SLAM map.
inline constexpr double kMaxReprojectionPx = 1.0;

// The first of a pair's checks a triangulated match fails, in this order: no triangulation or a
// depth outside `range`, a parallax outside [parallax_min_deg, parallax_max_deg], more than
// kMaxReprojectionPx from the epipolar line; kPass when it fails none.
enum class TriangulationCheck { kPass, kDepth, kParallax, kReprojection };
TriangulationCheck check_triangulated(const std::optional<Triangulated>& tri, const DepthRange& range,
                                      const DensifyConfig& config);
// Propagation candidates must lie within this distance (px) of the epipolar line: the pixels the
// line passes through (half a pixel diagonal).
inline constexpr double kLineTolerancePx = 0.71;
// Marks a not yet computed entry of a ScoreBlock.
inline constexpr float kNotScored = -2.0f;

// Scores of second-image pixels against one first-image pixel, memoised for the 3 x 3 block
// around `centre` (other positions are computed each time).
struct ScoreBlock {
  ScoreBlock(const PairMatcher& m, cv::Point first_px, cv::Point centre_px) : matcher(m), first(first_px), centre(centre_px) {
    for (float& v : values) v = kNotScored;
  }
  float at(cv::Point q) {
    const cv::Point d = q - centre;
    if (d.x < -1 || d.x > 1 || d.y < -1 || d.y > 1) return matcher.score(first, q);
    float& v = values[(d.y + 1) * 3 + (d.x + 1)];
    if (v == kNotScored) v = matcher.score(first, q);
    return v;
  }
  const PairMatcher& matcher;
  cv::Point first, centre;
  float values[9];
};

// The last step of every match: integer match `second` (score `score`) of first pixel `first`,
// with `line` the epipolar line of `first` near the match. Along the line's dominant image axis,
// the match may first climb up to `climb` pixels to a better neighbour; it must then be a peak
// along that axis with all eight neighbours scorable (a best candidate on the rim of the scorable
// area is the slope of a peak outside it) and within kMaxReprojectionPx of the line. The sub-pixel
// position is the maximum, along the line, of the least-squares quadratic through the 3 x 3
// scores; it is triangulated and depth and parallax are checked. Counts the outcome in `counts`.
std::optional<PixelMatch> finish_match(const PairContext& ctx, cv::Point first, cv::Point second, float score,
                                       const PairGeometry::LocalLine& line, ScoreBlock& scores, int climb,
                                       RejectCounts& counts);

}  // namespace qdslam
