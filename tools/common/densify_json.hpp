// JSON of the densifier's statistics that qdslam-run's summary.json and qdslam-bench-dense share.
// Header-only; the tools share it.
#pragma once

#include <algorithm>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/base/stage_stats.hpp"
#include "core/dense/densifier.hpp"

namespace qdslam::tools {

// How the background threads kept up during a run: pairs they started on speculation, pairs
// densified again, pairs triangulated again (and the time that took, in pairs or finish()), and
// their wall time in pairs, fusion updates and the hook.
inline nlohmann::json densify_background_json(const DensifyStats& s) {
  return {{"pairs_speculative", s.pairs_speculative},
          {"pairs_redone", s.pairs_redone},
          {"pairs_retriangulated", s.pairs_retriangulated},
          {"pairs_dropped", s.pairs_dropped},
          {"retriangulation_ms", s.retriangulation_ms},
          {"pair_ms", s.background_pair_ms},
          {"fusion_ms", s.background_fusion_ms},
          {"hook_ms", s.background_hook_ms}};
}

// What the fusion saw of the recording's noise: the median and largest noise scale of the fused
// keyframes' consistency checks (1 = the depths agree as their geometry predicts).
inline nlohmann::json densify_quality_json(const DensifyStats& s) {
  return {{"noise_scale_median", s.noise_scale_median}, {"noise_scale_max", s.noise_scale_max}};
}

// How far the cloud lagged the camera (DensifyStats::cloud_lag_ms for the fused cloud,
// published_lag_ms for the post-processed one the server publishes): p50, p99 and max over the
// keyframes, in ms.
inline nlohmann::json lag_json(std::vector<double> lag) {
  const std::size_t n = lag.size();
  const double mx = lag.empty() ? 0.0 : *std::max_element(lag.begin(), lag.end());
  const double p50 = percentile(lag, 0.5), p99 = percentile(lag, 0.99);
  return {{"p50", p50}, {"p99", p99}, {"max", mx}, {"keyframes", n}};
}

// The held-out-view check (core/dense/held_out.hpp): the totals, then one row per keyframe.
// qdslam-eval consistency prints the same object that qdslam-run writes under dense.quality.
inline nlohmann::json held_out_json(const HeldOutReport& r) {
  nlohmann::json rows = nlohmann::json::array();
  for (const HeldOutKeyframe& k : r.keyframes)
    rows.push_back({{"keyframe", k.id},
                    {"own_pixels", k.own},
                    {"compared_pixels", k.compared},
                    {"agreeing_fraction", k.agreeing_fraction()},
                    {"median_relative", k.median_relative},
                    {"coverage", k.coverage()}});
  return {{"tolerance", r.tolerance},
          {"agreeing_fraction", r.agreeing_fraction},
          {"median_relative", r.median_relative},
          {"coverage", r.coverage},
          {"compared_pixels", r.compared},
          {"keyframes_checked", r.keyframes.size()},
          {"keyframes", std::move(rows)}};
}

}  // namespace qdslam::tools
