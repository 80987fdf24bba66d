// Command-line glue shared by the client programs: the DDS options every program takes
// (--domain, --namespace, --profile, --participant-profile, --loopback) and a stop signal
// (SIGINT/SIGTERM) that programs wait on together with their own condition.
#pragma once

#include <CLI/CLI.hpp>
#include <pthread.h>
#include <signal.h>

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>

#include "transport/slam_topics.hpp"

namespace qdslam::client {

struct DdsCli {
  transport::DdsOptions options;
  void add_to(CLI::App& app) {
    app.add_option("--domain", options.domain_id, "DDS domain id (ROS_DOMAIN_ID)")->check(CLI::Range(0, 232));
    app.add_option("--namespace", options.topic_namespace, "topic namespace: rt/<ns>/camera_pose, ...");
    app.add_option("--profile", options.profile_file, "Fast DDS XML profile file (transport/profiles/*.xml)")
        ->check(CLI::ExistingFile);
    app.add_option("--participant-profile", options.participant_profile,
                   "participant profile in the XML file (e.g. qdslam_or_network)");
    app.add_flag("--loopback", options.loopback_only, "loopback-only transport (nothing leaves this host)");
  }
};

// Blocks SIGINT and SIGTERM in every thread (call before creating DDS entities, whose threads
// inherit the mask) and turns them into a wake-up of wait_until().
class StopSignal {
 public:
  StopSignal() {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
    thread_ = std::thread([this, set] {
      int sig = 0;
      sigwait(&set, &sig);
      {
        std::lock_guard lock(mutex_);
        stopped_ = true;
      }
      changed_.notify_all();
    });
    thread_.detach();  // lives until the process ends (a signal or exit)
  }
  StopSignal(const StopSignal&) = delete;
  StopSignal& operator=(const StopSignal&) = delete;

  // Call after the program's condition may have changed.
  void notify() {
    { std::lock_guard lock(mutex_); }
    changed_.notify_all();
  }
  // Waits until done() holds, a signal arrived or the deadline passed. True iff done().
  template <class Clock, class Duration>
  bool wait_until(std::chrono::time_point<Clock, Duration> deadline, const std::function<bool()>& done) {
    std::unique_lock lock(mutex_);
    changed_.wait_until(lock, deadline, [&] { return stopped_ || done(); });
    return done();
  }
  bool stopped() const {
    std::lock_guard lock(mutex_);
    return stopped_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  bool stopped_ = false;
  std::thread thread_;
};

// Deadline for an optional --timeout in seconds (<= 0: none).
inline std::chrono::steady_clock::time_point deadline_after(double seconds) {
  // "No timeout" is a year: far enough, and safe from overflow in the timed waits.
  if (seconds <= 0) return std::chrono::steady_clock::now() + std::chrono::hours(24 * 365);
  return std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<long long>(seconds * 1000));
}

}  // namespace qdslam::client
