// Shared final checks of a keyframe pair's matches (see pair_context.hpp).
#include "core/dense/pair_context.hpp"

#include <algorithm>
#include <cstdlib>

namespace qdslam {

void RejectCounts::add(const RejectCounts& o) {
  tried += o.tried;
  no_candidate += o.no_candidate;
  low_score += o.low_score;
  ambiguous += o.ambiguous;
  depth += o.depth;
  parallax += o.parallax;
  reprojection += o.reprojection;
  no_peak += o.no_peak;
  textureless += o.textureless;
  accepted += o.accepted;
}

std::string RejectCounts::summary() const {
  return std::to_string(accepted) + " of " + std::to_string(tried) + " accepted (" + std::to_string(no_candidate) +
         " without a scorable candidate, " + std::to_string(low_score) + " below tau, " + std::to_string(ambiguous) +
         " ambiguous, " + std::to_string(no_peak) + " not a score peak, " + std::to_string(textureless) + " textureless, " + std::to_string(depth) + " bad depth, " + std::to_string(parallax) + " bad parallax, " +
         std::to_string(reprojection) + " off the epipolar line)";
}

PairContext::PairContext(const PairGeometry& geometry_, const PairMatcher& matcher_, const DensifyConfig& config_,
                         double median_depth_, const cv::Mat& valid_first_, const cv::Mat& valid_second_,
                         const WindowTexture* texture_)
    : geometry(geometry_), matcher(matcher_), config(config_), median_depth(median_depth_),
      depth_range(triangulation_depth_range(config_, median_depth_)), border(config_.window / 2),
      valid_first(valid_first_), valid_second(valid_second_), texture(texture_) {}

TriangulationCheck check_triangulated(const std::optional<Triangulated>& tri, const DepthRange& range,
                                      const DensifyConfig& config) {
  if (!tri || tri->depth < range.lo || tri->depth > range.hi) return TriangulationCheck::kDepth;
  if (tri->parallax_deg < config.parallax_min_deg || tri->parallax_deg > config.parallax_max_deg)
    return TriangulationCheck::kParallax;
  if (tri->reprojection_px > kMaxReprojectionPx) return TriangulationCheck::kReprojection;
  return TriangulationCheck::kPass;
}

bool PairContext::usable_first(int x, int y) const {
  const int w = geometry.first().width(), h = geometry.first().height();
  if (x < border || y < border || x >= w - border || y >= h - border) return false;
  if (!valid_first.empty() && valid_first.at<std::uint8_t>(y, x) == 0) return false;
  return geometry.rays_first().valid(x, y);
}

bool PairContext::usable_second(int x, int y) const {
  const int w = geometry.second().width(), h = geometry.second().height();
  if (x < border || y < border || x >= w - border || y >= h - border) return false;
  return valid_second.empty() || valid_second.at<std::uint8_t>(y, x) != 0;
}

std::optional<PixelMatch> finish_match(const PairContext& ctx, cv::Point first, cv::Point second, float score,
                                       const PairGeometry::LocalLine& line, ScoreBlock& scores, int climb,
                                       RejectCounts& counts) {
  const bool horizontal = std::abs(line.direction.x()) >= std::abs(line.direction.y());
  const cv::Point step = horizontal ? cv::Point(1, 0) : cv::Point(0, 1);
  float lo = scores.at(second - step), hi = scores.at(second + step);
  for (int i = 0; i < climb && std::max(lo, hi) > score; ++i) {
    if (hi > lo) {
      second += step;
      lo = score;
      score = hi;
      hi = scores.at(second + step);
    } else {
      second -= step;
      hi = score;
      score = lo;
      lo = scores.at(second - step);
    }
  }
  if (lo <= -1.0f || hi <= -1.0f || lo > score || hi > score) {
    ++counts.no_peak;
    return std::nullopt;
  }
  const Eigen::Vector2d normal(-line.direction.y(), line.direction.x());
  const Eigen::Vector2d centre(second.x, second.y);
  if (std::abs(normal.dot(centre - line.point)) > kMaxReprojectionPx) {
    ++counts.reprojection;
    return std::nullopt;
  }
  // Least-squares quadratic through the 3x3 scores around the match, maximised along the line:
  // the constrained peak. (A parabola along an image axis would be biased whenever the line is
  // oblique and the score peak elongated.)
  double S = 0, Sx = 0, Sy = 0, Sxx = 0, Syy = 0, Sxy = 0;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
      const float v = (dx == 0 && dy == 0) ? score : scores.at({second.x + dx, second.y + dy});
      if (v <= -1.0f) {
        ++counts.no_peak;
        return std::nullopt;
      }
      const double lv = v;
      S += lv;
      Sx += dx * lv;
      Sy += dy * lv;
      Sxx += dx * dx * lv;
      Syy += dy * dy * lv;
      Sxy += dx * dy * lv;
    }
  const double b = Sx / 6.0, c = Sy / 6.0, e = Sxy / 4.0, d = Sxx / 2.0 - S / 3.0, f = Syy / 2.0 - S / 3.0;
  // Along p(t) = p0 + t * dir, p0 the line's point closest to the match (block coordinates).
  const Eigen::Vector2d& dir = line.direction;
  const Eigen::Vector2d p0 = (line.point - centre) - dir * dir.dot(line.point - centre);
  const double A = d * dir.x() * dir.x() + e * dir.x() * dir.y() + f * dir.y() * dir.y();
  const double B = b * dir.x() + c * dir.y() + 2.0 * d * p0.x() * dir.x() + e * (p0.x() * dir.y() + p0.y() * dir.x()) +
                   2.0 * f * p0.y() * dir.y();
  if (!(A < 0.0)) {
    ++counts.no_peak;
    return std::nullopt;
  }
  const double t = -B / (2.0 * A);
  if (std::abs(t) > 1.0) {
    ++counts.no_peak;
    return std::nullopt;
  }
  const Eigen::Vector2d px = centre + p0 + t * dir;
  const auto tri = ctx.geometry.triangulate(first.x, first.y, px);
  switch (check_triangulated(tri, ctx.depth_range, ctx.config)) {
    case TriangulationCheck::kPass:
      break;
    case TriangulationCheck::kDepth:
      ++counts.depth;
      return std::nullopt;
    case TriangulationCheck::kParallax:
      ++counts.parallax;
      return std::nullopt;
    case TriangulationCheck::kReprojection:
      ++counts.reprojection;
      return std::nullopt;
  }
  ++counts.accepted;
  PixelMatch m;
  m.first = first;
  m.second = second;
  m.second_px = px;
  m.score = score;
  m.depth = static_cast<float>(tri->depth);
  m.sigma = static_cast<float>(kMatchSigmaPx * tri->depth_per_px);
  return m;
}

}  // namespace qdslam
