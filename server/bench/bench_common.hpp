// What the endpoint benchmarks (qdslam-bench-igtl, qdslam-bench-viewer) share: latency summaries,
// a sink that drops everything (DDS's place in pipeline runs), and the rotated rounds of the
// stall comparison.
#pragma once

#include <algorithm>
#include <functional>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/base/stage_stats.hpp"
#include "server/pipeline/publish_sink.hpp"

namespace qdslam::server::bench {

// n, p50_ms, p99_ms, max_ms of the samples.
inline nlohmann::json summary(std::vector<double> ms) {
  nlohmann::json j;
  j["n"] = ms.size();
  if (ms.empty()) return j;
  j["p50_ms"] = percentile(ms, 0.5);
  j["p99_ms"] = percentile(ms, 0.99);
  j["max_ms"] = *std::max_element(ms.begin(), ms.end());
  return j;
}

// A sink that takes everything and keeps nothing.
class NullSink final : public PublishSink {
 public:
  void pose(const StampedPose&) override {}
  void keyframes(double, const Trajectory&) override {}
  void sparse_map(double, std::shared_ptr<const PointCloud>) override {}
  void dense_cloud(double, std::shared_ptr<const PointCloud>) override {}
  void status(const transport::Status&) override {}
};

// Runs run(case) `rounds` times per case, the order rotated each round (so that a machine getting
// slower or faster during the runs favours no case), and summarises the samples per case with
// the change of p50 and p99 against the first case.
inline nlohmann::json compare_cases(const std::vector<std::string>& cases, int rounds,
                                    const std::function<std::vector<double>(const std::string&)>& run) {
  std::map<std::string, std::vector<double>> samples;
  for (int r = 0; r < rounds; ++r) {
    for (std::size_t k = 0; k < cases.size(); ++k) {
      const std::string& c = cases[(k + static_cast<std::size_t>(r)) % cases.size()];
      const auto v = run(c);
      samples[c].insert(samples[c].end(), v.begin(), v.end());
      std::cerr << "round " << r + 1 << "/" << rounds << " " << c << ": " << v.size() << " frames\n";
    }
  }
  nlohmann::json j;
  const nlohmann::json base = summary(samples[cases.front()]);
  for (const auto& c : cases) {
    nlohmann::json s = summary(samples[c]);
    if (c != cases.front()) {
      s["p50_change"] = s["p50_ms"].get<double>() / base["p50_ms"].get<double>() - 1.0;
      s["p99_change"] = s["p99_ms"].get<double>() / base["p99_ms"].get<double>() - 1.0;
    }
    j[c] = s;
  }
  return j;
}

}  // namespace qdslam::server::bench
