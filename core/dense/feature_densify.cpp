// Epipolar search of unmatched keypoints and seeds from map points (see feature_densify.hpp).
#include "core/dense/feature_densify.hpp"

#include <cmath>

namespace qdslam {
namespace {

// Half-size of the window searched around a map point's projection in the second image (px).
constexpr int kSeedSearchRadius = 2;

cv::Point round_point(const Eigen::Vector2d& p) {
  return {static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y()))};
}

}  // namespace

std::vector<PixelMatch> densify_features(const PairContext& ctx, const std::vector<cv::KeyPoint>& keypoints,
                                         RejectCounts& counts) {
  std::vector<PixelMatch> out;
  const DensifyConfig& c = ctx.config;
  const double dmin = c.depth_min_factor * ctx.median_depth, dmax = c.depth_max_factor * ctx.median_depth;
  for (const cv::KeyPoint& kp : keypoints) {
    const cv::Point u = round_point({kp.pt.x, kp.pt.y});
    ++counts.tried;
    if (!ctx.usable_first(u.x, u.y)) {
      ++counts.no_candidate;
      continue;
    }
    const std::vector<cv::Point> cands =
        ctx.geometry.epipolar_candidates(u.x, u.y, dmin, dmax, c.epipolar_band_px, ctx.border);
    if (cands.empty()) {
      ++counts.no_candidate;
      continue;
    }
    const PairMatcher::Best best = ctx.matcher.best_of(u, cands);
    if (best.index < 0 || best.score <= -1.0f) {
      ++counts.no_candidate;
      continue;
    }
    if (best.score < c.tau) {
      ++counts.low_score;
      continue;
    }
    if (best.second_score > -1.0f && (1.0 - best.second_score) * kAmbiguityRatio < (1.0 - best.score)) {
      ++counts.ambiguous;
      continue;
    }
    const cv::Point v = cands[static_cast<std::size_t>(best.index)];
    const auto rough = ctx.geometry.triangulate(u.x, u.y, Eigen::Vector2d(v.x, v.y));
    const auto line = rough ? ctx.geometry.local_line(u.x, u.y, rough->depth) : std::nullopt;
    if (!line) {
      ++counts.depth;
      continue;
    }
    if (!ctx.textured(u.x, u.y, line->direction)) {
      ++counts.textureless;
      continue;
    }
    ScoreBlock scores(ctx.matcher, u, v);
    if (auto m = finish_match(ctx, u, v, best.score, *line, scores, 2, counts)) out.push_back(*m);
  }
  return out;
}

std::vector<PixelMatch> seeds_from_points(const PairContext& ctx, const std::vector<Eigen::Vector3d>& points_first,
                                          RejectCounts& counts) {
  std::vector<PixelMatch> out;
  for (const Eigen::Vector3d& p : points_first) {
    ++counts.tried;
    const auto px1 = ctx.geometry.first().project(p);
    const auto px2 = ctx.geometry.project_second(p);
    if (!px1 || !px2) {
      ++counts.depth;
      continue;
    }
    const cv::Point u = round_point(*px1), v0 = round_point(*px2);
    if (!ctx.usable_first(u.x, u.y)) {
      ++counts.no_candidate;
      continue;
    }
    float best = -1.0f;
    cv::Point v = v0;
    for (int dy = -kSeedSearchRadius; dy <= kSeedSearchRadius; ++dy)
      for (int dx = -kSeedSearchRadius; dx <= kSeedSearchRadius; ++dx) {
        const cv::Point q(v0.x + dx, v0.y + dy);
        if (!ctx.usable_second(q.x, q.y)) continue;
        const float s = ctx.matcher.score(u, q);
        if (s > best) {
          best = s;
          v = q;
        }
      }
    if (best <= -1.0f) {
      ++counts.no_candidate;
      continue;
    }
    if (best < ctx.config.tau) {
      ++counts.low_score;
      continue;
    }
    const auto line = ctx.geometry.local_line(u.x, u.y, p.z());
    if (!line) {
      ++counts.depth;
      continue;
    }
    if (!ctx.textured(u.x, u.y, line->direction)) {
      ++counts.textureless;
      continue;
    }
    ScoreBlock scores(ctx.matcher, u, v);
    if (auto m = finish_match(ctx, u, v, best, *line, scores, 1, counts)) out.push_back(*m);
  }
  return out;
}

}  // namespace qdslam
