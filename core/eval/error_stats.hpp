// Summary statistics of a set of non-negative errors (distances, angles), shared by the
// trajectory and cloud evaluators so that both report RMSE/mean/median/max the same way.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <vector>

namespace qdslam {

struct ErrorStats {
  std::size_t count = 0;
  double rmse = 0.0;
  double mean = 0.0;
  double median = 0.0;
  double min = 0.0;
  double max = 0.0;
};

// Throws InputError when `errors` is empty: a statistic of nothing is a caller bug or bad input.
ErrorStats compute_error_stats(const std::vector<double>& errors);

// Percentile p in [0, 100] with linear interpolation between order statistics (NumPy's default),
// so p=50 is the median and p=100 the maximum. `sorted` must be ascending and non-empty.
double percentile_sorted(const std::vector<double>& sorted, double p);

void to_json(nlohmann::json& j, const ErrorStats& s);

}  // namespace qdslam
