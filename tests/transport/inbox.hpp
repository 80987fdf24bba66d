// Test helper: collects values delivered on DDS threads and lets the test wait (bounded, on a
// condition variable) until enough have arrived.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <mutex>
#include <unistd.h>
#include <vector>

namespace qdslam::testing {

template <class T>
class Inbox {
 public:
  void push(T value) {
    {
      std::lock_guard lock(mutex_);
      items_.push_back(std::move(value));
    }
    changed_.notify_all();
  }
  // True once at least n values arrived; false at the timeout.
  bool wait_for(std::size_t n, std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, timeout, [&] { return items_.size() >= n; });
  }
  std::vector<T> items() const {
    std::lock_guard lock(mutex_);
    return items_;
  }
  std::size_t size() const {
    std::lock_guard lock(mutex_);
    return items_.size();
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<T> items_;
};

// A domain id per test process (tests also run in their own network namespace; distinct
// domains keep shared-memory ports of parallel tests apart as well).
inline int test_domain() { return 1 + static_cast<int>(getpid() % 200); }

}  // namespace qdslam::testing
