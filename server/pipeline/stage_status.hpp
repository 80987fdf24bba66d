// A stage's row of the status topic (transport::StageStatus) from its StageStats: latency
// percentiles, counters, and the queue depth and capacity the caller knows. Used by the server
// pipeline for its stages and by the sinks that have stages of their own (OpenIGTLink).
#pragma once

#include <cstddef>
#include <cstdint>

#include "core/base/stage.hpp"
#include "core/base/stage_stats.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::server {

inline transport::StageStatus stage_status(const StageStats& s, std::size_t depth = 0, std::size_t capacity = 0) {
  transport::StageStatus st;
  st.name = s.name();
  const LatencySummary l = s.latency();
  st.latency_p50_ms = l.p50_ms;
  st.latency_p99_ms = l.p99_ms;
  st.queue_depth = static_cast<std::uint32_t>(depth);
  st.queue_capacity = static_cast<std::uint32_t>(capacity);
  st.processed = s.processed();
  st.dropped = s.dropped();
  return st;
}

// A Stage's own: what is in flight of its lane's capacity, and its thread's CPU time.
template <class T>
transport::StageStatus stage_status(const Stage<T>& s) {
  transport::StageStatus st = stage_status(s.stats(), s.in_flight(), s.capacity());
  st.cpu_s = s.cpu_ms() / 1e3;
  return st;
}

}  // namespace qdslam::server
