// Per-stage measurements, kept by every Stage (stage.hpp) and reported on the server's status
// topic: latency percentiles over a sliding window of the most recent samples, and monotonically
// increasing counters (processed / dropped). Written by the stage's thread, read by the status
// thread; both sides only take a short lock.
#pragma once

#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

namespace qdslam {

struct LatencySummary {
  double p50_ms = 0.0, p99_ms = 0.0;
  std::size_t samples = 0;  // in the window
};

class StageStats {
 public:
  explicit StageStats(std::string name, std::size_t window = 512);

  void add_latency(double ms);
  void add_processed(std::uint64_t n = 1);
  void add_dropped(std::uint64_t n = 1);

  const std::string& name() const { return name_; }
  LatencySummary latency() const;
  std::uint64_t processed() const;
  std::uint64_t dropped() const;

 private:
  std::string name_;
  mutable std::mutex mutex_;
  std::vector<double> ring_;
  std::size_t next_ = 0;
  bool full_ = false;
  std::uint64_t processed_ = 0, dropped_ = 0;
};

// Nearest-rank percentile of unsorted samples (the vector is reordered); 0 for none. p in [0, 1].
double percentile(std::vector<double>& samples, double p);

}  // namespace qdslam
