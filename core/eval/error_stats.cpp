// Error statistics (see error_stats.hpp).
#include "core/eval/error_stats.hpp"

#include <algorithm>
#include <cmath>

#include "core/base/error.hpp"

namespace qdslam {

double percentile_sorted(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) throw InputError("percentile of an empty set");
  const double pos = std::clamp(p, 0.0, 100.0) / 100.0 * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  const double frac = pos - static_cast<double>(lo);
  return sorted[lo] + frac * (sorted[hi] - sorted[lo]);
}

ErrorStats compute_error_stats(const std::vector<double>& errors) {
  if (errors.empty()) throw InputError("error statistics of an empty set");
  std::vector<double> sorted = errors;
  std::sort(sorted.begin(), sorted.end());
  double sum = 0.0;
  double sum_sq = 0.0;
  for (double e : sorted) {
    sum += e;
    sum_sq += e * e;
  }
  const auto n = static_cast<double>(sorted.size());
  ErrorStats s;
  s.count = sorted.size();
  s.rmse = std::sqrt(sum_sq / n);
  s.mean = sum / n;
  s.median = percentile_sorted(sorted, 50.0);
  s.min = sorted.front();
  s.max = sorted.back();
  return s;
}

void to_json(nlohmann::json& j, const ErrorStats& s) {
  j = nlohmann::json{{"count", s.count},   {"rmse", s.rmse}, {"mean", s.mean},
                     {"median", s.median}, {"min", s.min},   {"max", s.max}};
}

}  // namespace qdslam
