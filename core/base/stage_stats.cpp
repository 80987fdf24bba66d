// StageStats (see stage_stats.hpp).
#include "core/base/stage_stats.hpp"

#include <algorithm>
#include <cmath>

namespace qdslam {

StageStats::StageStats(std::string name, std::size_t window)
    : name_(std::move(name)), ring_(std::max<std::size_t>(window, 1)) {}

void StageStats::add_latency(double ms) {
  std::lock_guard lock(mutex_);
  ring_[next_] = ms;
  next_ = (next_ + 1) % ring_.size();
  if (next_ == 0) full_ = true;
}

void StageStats::add_processed(std::uint64_t n) {
  std::lock_guard lock(mutex_);
  processed_ += n;
}

void StageStats::add_dropped(std::uint64_t n) {
  std::lock_guard lock(mutex_);
  dropped_ += n;
}

LatencySummary StageStats::latency() const {
  std::vector<double> s;
  {
    std::lock_guard lock(mutex_);
    s.assign(ring_.begin(), full_ ? ring_.end() : ring_.begin() + static_cast<std::ptrdiff_t>(next_));
  }
  LatencySummary out;
  out.samples = s.size();
  out.p50_ms = percentile(s, 0.50);
  out.p99_ms = percentile(s, 0.99);
  return out;
}

std::uint64_t StageStats::processed() const {
  std::lock_guard lock(mutex_);
  return processed_;
}

std::uint64_t StageStats::dropped() const {
  std::lock_guard lock(mutex_);
  return dropped_;
}

double percentile(std::vector<double>& samples, double p) {
  if (samples.empty()) return 0.0;
  const double clamped = std::clamp(p, 0.0, 1.0);
  // Nearest rank: the smallest sample with at least p of the samples at or below it.
  auto rank = static_cast<std::size_t>(std::ceil(clamped * static_cast<double>(samples.size())));
  rank = std::clamp<std::size_t>(rank, 1, samples.size());
  auto nth = samples.begin() + static_cast<std::ptrdiff_t>(rank - 1);
  std::nth_element(samples.begin(), nth, samples.end());
  return *nth;
}

}  // namespace qdslam
