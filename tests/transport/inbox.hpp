// Test helper: collects values delivered on DDS threads and lets the test wait (bounded, on a
// condition variable) until enough have arrived.
#pragma once

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <string>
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
// domains keep shared-memory ports of parallel tests apart as well, /dev/shm being shared by
// every namespace). The pid alone (pid % 200) can give two tests running at once the same
// domain, so each domain is claimed with a lock file in the temp directory, held until the
// process exits; the pid only chooses where the search starts.
inline int test_domain() {
  static const int domain = [] {
    constexpr int kDomains = 200;
    const auto dir = std::filesystem::temp_directory_path();
    const int start = static_cast<int>(getpid() % kDomains);
    for (int k = 0; k < kDomains; ++k) {
      const int d = 1 + (start + k) % kDomains;
      const std::string path = (dir / ("qdslam_test_dds_domain_" + std::to_string(d) + ".lock")).string();
      const int fd = ::open(path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0666);
      if (fd < 0) continue;
      if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return d;  // fd stays open: the claim lasts the process
      ::close(fd);
    }
    return 1 + start;  // every domain claimed: share one, as before
  }();
  return domain;
}

}  // namespace qdslam::testing
