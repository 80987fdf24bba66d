// Internal to transport: a latest-wins mailbox drained by its own thread. The publisher's
// publish_* calls only post here (a move under a mutex), so a writer stalled by a slow reader
// holds up its own topic's thread, never the caller (tracking) or another topic. `depth` values
// may wait (1 for clouds and status: only the newest matters; more for poses, so that a burst
// while the thread waits for a CPU is sent in order, not thinned); beyond it the oldest goes.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>

#include "core/base/log.hpp"

namespace qdslam::transport::detail {

template <class T>
class LatestWorker {
 public:
  using Sink = std::function<void(T&)>;

  LatestWorker(std::string name, Sink sink, std::size_t depth = 1)
      : name_(std::move(name)), sink_(std::move(sink)), depth_(depth < 1 ? 1 : depth) {
    thread_ = std::thread([this] { run(); });
  }
  ~LatestWorker() { stop(); }
  LatestWorker(const LatestWorker&) = delete;
  LatestWorker& operator=(const LatestWorker&) = delete;

  // Queues the value; when `depth` values already wait, the oldest is dropped (counted in replaced()).
  void post(T value) {
    {
      std::lock_guard lock(mutex_);
      if (stopping_) return;
      if (waiting_.size() >= depth_) {
        waiting_.pop_front();
        ++replaced_;
      }
      waiting_.push_back(std::move(value));
      ++posted_;
    }
    wake_.notify_one();
  }

  // Waits until everything posted so far has been through the sink; false on timeout.
  template <class Rep, class Period>
  bool flush(std::chrono::duration<Rep, Period> timeout) {
    if (timeout.count() <= 0) return false;
    std::unique_lock lock(mutex_);
    const std::uint64_t target = posted_;
    return done_.wait_for(lock, timeout, [&] { return handled_ + replaced_ >= target || stopping_; });
  }

  std::uint64_t replaced() const {
    std::lock_guard lock(mutex_);
    return replaced_;
  }

  // Sends what is still waiting, then ends the thread.
  void stop() {
    {
      std::lock_guard lock(mutex_);
      if (stopping_ && !thread_.joinable()) return;
      stopping_ = true;
    }
    wake_.notify_one();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void run() {
    std::unique_lock lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return !waiting_.empty() || stopping_; });
      if (waiting_.empty()) return;  // stopping with nothing left to send
      T value = std::move(waiting_.front());
      waiting_.pop_front();
      lock.unlock();
      try {
        sink_(value);
      } catch (const std::exception& e) {
        qdslam::log().warn("dds: publishing {} failed: {}", name_, e.what());
      }
      lock.lock();
      ++handled_;
      done_.notify_all();
    }
  }

  const std::string name_;
  const Sink sink_;
  const std::size_t depth_;
  mutable std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::deque<T> waiting_;
  std::uint64_t posted_ = 0, handled_ = 0, replaced_ = 0;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace qdslam::transport::detail
