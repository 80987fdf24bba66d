// LatestWinsLane (see latest_lane.hpp).
#include "server/pipeline/latest_lane.hpp"

#include <limits>

#include "core/base/log.hpp"

namespace qdslam::server {

LatestWinsLane::LatestWinsLane(std::vector<std::string> topics) : slots_(topics.size()), order_(topics.size(), 0) {
  for (auto& t : topics) stats_.push_back(std::make_unique<StageStats>(std::move(t)));
  thread_ = std::thread([this] { run(); });
}

LatestWinsLane::~LatestWinsLane() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
    wake_.notify_all();
  }
  thread_.join();
}

void LatestWinsLane::post(std::size_t topic, std::function<void()> job) {
  std::lock_guard lock(mutex_);
  if (slots_[topic]) stats_[topic]->add_dropped();
  slots_[topic] = std::move(job);
  order_[topic] = ++counter_;
  wake_.notify_one();
}

std::size_t LatestWinsLane::pending() const {
  std::lock_guard lock(mutex_);
  std::size_t n = running_job_ ? 1 : 0;
  for (const auto& s : slots_) n += s ? 1 : 0;
  return n;
}

bool LatestWinsLane::drain(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return idle_.wait_for(lock, timeout, [&] {
    if (running_job_) return false;
    for (const auto& s : slots_)
      if (s) return false;
    return true;
  });
}

void LatestWinsLane::run() {
  std::unique_lock lock(mutex_);
  for (;;) {
    std::size_t pick = slots_.size();
    std::uint64_t oldest = std::numeric_limits<std::uint64_t>::max();
    for (std::size_t i = 0; i < slots_.size(); ++i) {
      if (slots_[i] && order_[i] < oldest) {
        oldest = order_[i];
        pick = i;
      }
    }
    if (pick == slots_.size()) {
      idle_.notify_all();
      if (stop_) return;
      wake_.wait(lock);
      continue;
    }
    std::function<void()> job = std::move(*slots_[pick]);
    slots_[pick].reset();
    running_job_ = true;
    lock.unlock();
    const auto t0 = std::chrono::steady_clock::now();
    try {
      job();
      stats_[pick]->add_latency(ms_since(t0));
      stats_[pick]->add_processed();
    } catch (const std::exception& e) {
      stats_[pick]->add_dropped();
      log().error("publishing {} failed: {}", stats_[pick]->name(), e.what());
    }
    lock.lock();
    running_job_ = false;
  }
}

}  // namespace qdslam::server
