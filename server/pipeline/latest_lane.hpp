// A worker thread with one latest-wins slot per topic: post() replaces the topic's job if it has
// not run yet (the replaced one is counted as dropped), so a slow consumer downstream (a stalled
// subscriber, a big cloud being serialised) never makes the producer wait and never builds a
// backlog. Used for the publishing stage: map snapshots are turned into clouds here, off the
// mapping thread.
#pragma once

#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "server/pipeline/stage_stats.hpp"

namespace qdslam::server {

class LatestWinsLane {
 public:
  // One slot per topic; each topic's StageStats carry its name.
  explicit LatestWinsLane(std::vector<std::string> topics);
  ~LatestWinsLane();  // runs what is pending, then joins
  LatestWinsLane(const LatestWinsLane&) = delete;
  LatestWinsLane& operator=(const LatestWinsLane&) = delete;

  // Never blocks on the job. Exceptions thrown by a job are logged and counted as dropped.
  void post(std::size_t topic, std::function<void()> job);
  // Waits until nothing is pending or running; false on timeout.
  bool drain(std::chrono::milliseconds timeout);
  // Jobs waiting or running.
  std::size_t pending() const;

  const StageStats& stats(std::size_t topic) const { return *stats_[topic]; }
  std::size_t topics() const { return stats_.size(); }

 private:
  void run();

  std::vector<std::unique_ptr<StageStats>> stats_;
  mutable std::mutex mutex_;
  std::condition_variable wake_, idle_;
  std::vector<std::optional<std::function<void()>>> slots_;
  std::vector<std::uint64_t> order_;  // post counter per slot: oldest pending runs first
  std::uint64_t counter_ = 0;
  bool running_job_ = false;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace qdslam::server
