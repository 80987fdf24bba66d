// A lane: the typed queue between two stages (stage.hpp), with its policy for when it is full.
// Every queue between qdslam's threads is a Lane, so each policy has one implementation:
//
//   kBlocking   bounded; push() waits for room. Nothing is lost and the producer slows to the
//               consumer's pace: a recording replayed as fast as the stages go.
//   kDropOldest bounded; push() never waits, and when the lane is full the oldest value goes
//               (counted in dropped()). A camera, which cannot wait, feeding tracking; a topic
//               whose burst should be sent in order rather than thinned.
//   kLatestWins kDropOldest with room for one: only the newest value matters (map snapshots to
//               publish, clouds, status).
//
// push_urgent() bypasses the policy for control messages that must never be lost or wait (the
// initial map and a reset for local mapping): it may exceed the capacity by the few such messages.
// Shutdown is close(): later pushes are refused, consumers drain what is left, then pop() returns
// nullopt; close_and_discard() also throws away what is left. Waiting is on condition variables,
// never polling. All methods are thread-safe.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <mutex>
#include <optional>

namespace qdslam {

enum class LanePolicy { kBlocking, kDropOldest, kLatestWins };

inline const char* to_string(LanePolicy p) {
  switch (p) {
    case LanePolicy::kBlocking:
      return "blocking";
    case LanePolicy::kDropOldest:
      return "drop-oldest";
    case LanePolicy::kLatestWins:
      return "latest-wins";
  }
  return "?";
}

template <class T>
class Lane {
 public:
  // `capacity` 0 is taken as 1; kLatestWins always holds one value.
  Lane(LanePolicy policy, std::size_t capacity)
      : policy_(policy), capacity_(policy == LanePolicy::kLatestWins ? 1 : (capacity ? capacity : 1)) {}
  Lane(const Lane&) = delete;
  Lane& operator=(const Lane&) = delete;

  // By the policy (above). Returns false, and drops `value`, once the lane is closed.
  // `dropped_one`, if given, tells whether this push made the policy drop the oldest value.
  bool push(T value, bool* dropped_one = nullptr) {
    std::unique_lock lock(mutex_);
    if (dropped_one) *dropped_one = false;
    if (policy_ == LanePolicy::kBlocking) {
      not_full_.wait(lock, [&] { return closed_ || items_.size() < capacity_; });
    } else if (!closed_ && items_.size() >= capacity_) {
      items_.pop_front();
      ++dropped_;
      if (dropped_one) *dropped_one = true;
    }
    if (closed_) return false;
    items_.push_back(std::move(value));
    not_empty_.notify_one();
    return true;
  }
  // Never waits and never drops while open, whatever the policy.
  bool push_urgent(T value) {
    std::lock_guard lock(mutex_);
    if (closed_) return false;
    items_.push_back(std::move(value));
    not_empty_.notify_one();
    return true;
  }
  // Waits for a value; nullopt once closed and empty.
  std::optional<T> pop() {
    std::unique_lock lock(mutex_);
    not_empty_.wait(lock, [&] { return closed_ || !items_.empty(); });
    return take_locked();
  }
  // Never waits: nullopt when empty.
  std::optional<T> try_pop() {
    std::lock_guard lock(mutex_);
    return take_locked();
  }
  // Waits for a value until `deadline`; nullopt at the deadline, once closed and empty, or when
  // wake() was called (since the last pop_until that returned for it): for a consumer that also
  // waits for other events (a device lost, an interrupt) that it checks after each return.
  std::optional<T> pop_until(std::chrono::steady_clock::time_point deadline) {
    std::unique_lock lock(mutex_);
    not_empty_.wait_until(lock, deadline, [&] { return closed_ || woken_ || !items_.empty(); });
    if (woken_ && items_.empty()) {
      woken_ = false;
      return std::nullopt;
    }
    return take_locked();
  }
  // Makes a waiting pop_until (or the next one) return; values are not touched.
  void wake() {
    std::lock_guard lock(mutex_);
    woken_ = true;
    not_empty_.notify_all();
  }
  // Drops every waiting value (not counted in dropped()); the lane stays open.
  void clear() {
    std::lock_guard lock(mutex_);
    items_.clear();
    not_full_.notify_all();
  }
  void close() {
    std::lock_guard lock(mutex_);
    closed_ = true;
    not_empty_.notify_all();
    not_full_.notify_all();
  }
  // close(), and the values still waiting are discarded (not counted in dropped()): how many.
  std::size_t close_and_discard() {
    std::lock_guard lock(mutex_);
    closed_ = true;
    const std::size_t n = items_.size();
    items_.clear();
    not_empty_.notify_all();
    not_full_.notify_all();
    return n;
  }

  std::size_t size() const {
    std::lock_guard lock(mutex_);
    return items_.size();
  }
  bool full() const {
    std::lock_guard lock(mutex_);
    return items_.size() >= capacity_;
  }
  // Values the policy dropped so far.
  std::size_t dropped() const {
    std::lock_guard lock(mutex_);
    return dropped_;
  }
  bool closed() const {
    std::lock_guard lock(mutex_);
    return closed_;
  }
  std::size_t capacity() const { return capacity_; }
  LanePolicy policy() const { return policy_; }

 private:
  std::optional<T> take_locked() {
    if (items_.empty()) return std::nullopt;
    std::optional<T> v(std::move(items_.front()));
    items_.pop_front();
    not_full_.notify_one();
    return v;
  }

  const LanePolicy policy_;
  const std::size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable not_empty_, not_full_;
  std::deque<T> items_;
  bool closed_ = false;
  bool woken_ = false;
  std::size_t dropped_ = 0;
};

}  // namespace qdslam
