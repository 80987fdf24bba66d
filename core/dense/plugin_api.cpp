// Out-of-line parts of the plugin interfaces (plugin_api.hpp).
#include "core/dense/plugin_api.hpp"

#include <cstdlib>

namespace qdslam {

const char* to_string(PluginKind kind) {
  switch (kind) {
    case PluginKind::kMatcher: return "matcher";
    case PluginKind::kOutlierFilter: return "outlier_filter";
    case PluginKind::kDenoiser: return "denoiser";
  }
  return "unknown";
}

PairMatcher::Best PairMatcher::best_of(cv::Point a, std::span<const cv::Point> candidates) const {
  std::vector<float> scores(candidates.size(), -1.0f);
  Best best;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    scores[i] = score(a, candidates[i]);
    if (scores[i] > best.score) {
      best.score = scores[i];
      best.index = static_cast<int>(i);
    }
  }
  if (best.index < 0) return best;
  // The runner-up must lie away from the winner's own peak, or every smooth peak is ambiguous.
  const cv::Point w = candidates[static_cast<std::size_t>(best.index)];
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    const cv::Point d = candidates[i] - w;
    if (std::abs(d.x) <= 2 && std::abs(d.y) <= 2) continue;
    best.second_score = std::max(best.second_score, scores[i]);
  }
  return best;
}

}  // namespace qdslam
