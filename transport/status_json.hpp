// The status topic's sample as JSON, one key per field (the stages as an array of objects): what
// qdslam-echo --json prints and what the browser view sends. Header-only (nlohmann/json).
#pragma once

#include <nlohmann/json.hpp>

#include "transport/slam_topics.hpp"

namespace qdslam::transport {

inline nlohmann::json status_json(const Status& s) {
  nlohmann::json stages = nlohmann::json::array();
  for (const auto& st : s.stages)
    stages.push_back({{"name", st.name},
                      {"latency_p50_ms", st.latency_p50_ms},
                      {"latency_p99_ms", st.latency_p99_ms},
                      {"queue_depth", st.queue_depth},
                      {"queue_capacity", st.queue_capacity},
                      {"processed", st.processed},
                      {"dropped", st.dropped},
                      {"cpu_s", st.cpu_s}});
  return {{"stamp", s.stamp},
          {"tracking_state", s.tracking_state},
          {"tracking_reason", s.tracking_reason},
          {"fps", s.fps},
          {"stages", std::move(stages)},
          {"keyframes", s.keyframes},
          {"sparse_points", s.sparse_points},
          {"dense_points", s.dense_points},
          {"source_state", s.source_state},
          {"source_message", s.source_message},
          {"exploration_finished", s.exploration_finished},
          {"dense_agreement", s.dense_agreement},
          {"dense_median_relative", s.dense_median_relative},
          {"dense_coverage", s.dense_coverage},
          {"map_id", s.map_id},
          {"maps", s.maps},
          {"maps_in_atlas", s.maps_in_atlas},
          {"maps_merged", s.maps_merged},
          {"loops_closed", s.loops_closed}};
}

}  // namespace qdslam::transport
