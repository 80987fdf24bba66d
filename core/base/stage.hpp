// A stage: one step of the pipeline with a typed input lane (lane.hpp), the body that handles
// each value, and its statistics (stage_stats.hpp). Local mapping, publishing of map snapshots,
// every DDS topic's writer, the DDS command queue and the OpenIGTLink endpoint's channels are
// Stages; the server's capture lane is a Lane and its decode and tracking steps (a TBB flow graph)
// keep StageStats (server_pipeline.hpp); the densifier runs its own pair scheduling on
// StageThreads (densifier.hpp). docs/architecture.md draws them all.
//
// Run modes:
//   kSequential  post() runs the body at once on the caller's thread: deterministic, for tests
//                and offline runs. A body that throws propagates to the caller (and is counted).
//   kThreaded    post() hands the value to the lane by its policy and returns; the stage's own
//                thread (StageThreads) runs the body on each value in order. A body that throws is
//                logged and counted as dropped, and the stage goes on.
//
// Statistics: processed() and a latency window of the body's wall time per value; dropped() counts
// the values the lane's policy dropped plus the bodies that threw.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include "core/base/lane.hpp"
#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "core/base/stage_stats.hpp"
#include "core/base/stage_threads.hpp"

namespace qdslam {

enum class RunMode { kSequential, kThreaded };

struct StageOptions {
  std::string name;                           // in logs and the status topic
  LanePolicy policy = LanePolicy::kBlocking;  // of the input lane (threaded mode)
  std::size_t capacity = 1;                   // of the input lane (kLatestWins: always 1)
  RunMode mode = RunMode::kThreaded;
  StageThreadOptions thread{};  // of its thread (threaded mode): e.g. a lower priority
};

template <class T>
class Stage {
 public:
  using Body = std::function<void(T&)>;

  Stage(StageOptions options, Body body)
      : options_(std::move(options)),
        body_(std::move(body)),
        lane_(options_.policy, options_.capacity),
        stats_(options_.name) {
    if (options_.mode == RunMode::kThreaded)
      threads_ = std::make_unique<StageThreads>(options_.name, options_.thread, [this] { run(); });
  }
  // stop(): what is still waiting is handled first.
  ~Stage() { stop(); }
  Stage(const Stage&) = delete;
  Stage& operator=(const Stage&) = delete;

  // Sequential: handles `value` now. Threaded: pushes it by the lane's policy (kBlocking may wait
  // for room). False once stopped (the value is not handled).
  bool post(T value) { return enqueue(std::move(value), false); }
  // As post(), but never waits and never drops (Lane::push_urgent): control messages.
  bool post_urgent(T value) { return enqueue(std::move(value), true); }

  // Waits until every value posted so far has been handled or dropped; false on timeout.
  template <class Rep, class Period>
  bool flush(std::chrono::duration<Rep, Period> timeout) {
    if (options_.mode == RunMode::kSequential) return true;
    std::unique_lock lock(mutex_);
    const std::uint64_t target = posted_;
    return done_cv_.wait_for(lock, timeout, [&] { return settled_locked(target); });
  }
  void flush() {
    if (options_.mode == RunMode::kSequential) return;
    std::unique_lock lock(mutex_);
    const std::uint64_t target = posted_;
    done_cv_.wait(lock, [&] { return settled_locked(target); });
  }

  // Refuses new values, handles those still waiting, and ends the thread. Idempotent.
  void stop() {
    lane_.close();
    if (threads_) threads_->join();
  }
  // Refuses new values, discards those still waiting (counted as dropped), lets the one being
  // handled finish, and ends the thread: for work that is pointless once the process shuts down.
  void cancel() {
    const std::size_t n = lane_.close_and_discard();
    if (n) {
      stats_.add_dropped(n);
      std::lock_guard lock(mutex_);
      discarded_ += n;
      done_cv_.notify_all();
    }
    if (threads_) threads_->join();
  }

  // Values waiting in the lane.
  std::size_t waiting() const { return lane_.size(); }
  // Posted and neither handled nor dropped yet: waiting, being handled, or a producer waiting for room.
  std::size_t in_flight() const {
    std::lock_guard lock(mutex_);
    const std::uint64_t out = handled_ + discarded_ + lane_.dropped();
    return posted_ > out ? static_cast<std::size_t>(posted_ - out) : 0;
  }
  bool full() const { return lane_.full(); }
  // Values the lane's policy replaced by newer ones (stats().dropped() adds the bodies that threw).
  std::size_t replaced() const { return lane_.dropped(); }
  std::size_t capacity() const { return lane_.capacity(); }
  const StageStats& stats() const { return stats_; }
  // CPU time of the stage's own thread so far (ms); 0 in sequential mode (it runs on the caller's).
  double cpu_ms() const { return threads_ ? threads_->cpu_ms() : 0.0; }
  const StageOptions& options() const { return options_; }

 private:
  bool enqueue(T value, bool urgent) {
    if (options_.mode == RunMode::kSequential) {
      if (lane_.closed()) return false;
      handle(value, true);
      return true;
    }
    {
      std::lock_guard lock(mutex_);
      ++posted_;
    }
    bool dropped = false;
    const bool ok = urgent ? lane_.push_urgent(std::move(value)) : lane_.push(std::move(value), &dropped);
    if (!ok) {
      std::lock_guard lock(mutex_);
      --posted_;
      done_cv_.notify_all();
      return false;
    }
    if (dropped) {
      stats_.add_dropped();
      std::lock_guard lock(mutex_);
      done_cv_.notify_all();  // a flush may have waited for the value that was dropped
    }
    return true;
  }

  void handle(T& value, bool rethrow) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      body_(value);
    } catch (const std::exception& e) {
      stats_.add_dropped();
      if (rethrow) throw;
      log().error("{}: {}", options_.name, e.what());
      return;
    } catch (...) {
      stats_.add_dropped();
      if (rethrow) throw;
      log().error("{}: an exception that is not a std::exception", options_.name);
      return;
    }
    stats_.add_latency(ms_since(t0));
    stats_.add_processed();
  }

  void run() {
    while (std::optional<T> value = lane_.pop()) {
      handle(*value, false);
      std::lock_guard lock(mutex_);
      ++handled_;
      done_cv_.notify_all();
    }
    std::lock_guard lock(mutex_);
    finished_ = true;
    done_cv_.notify_all();
  }

  bool settled_locked(std::uint64_t target) const {
    return finished_ || handled_ + discarded_ + lane_.dropped() >= target;
  }

  const StageOptions options_;
  const Body body_;
  Lane<T> lane_;
  StageStats stats_;
  mutable std::mutex mutex_;  // guards the counters below
  std::condition_variable done_cv_;
  std::uint64_t posted_ = 0, handled_ = 0, discarded_ = 0;
  bool finished_ = false;
  std::unique_ptr<StageThreads> threads_;  // last: its thread uses everything above
};

}  // namespace qdslam
