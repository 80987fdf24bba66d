// Signals for the daemon without asynchronous handlers: SIGTERM, SIGINT and SIGHUP are blocked in
// the constructing thread (and so in every thread created after it: construct this first in
// main) and delivered through a signalfd that main() polls next to the pipeline's done fd.
#pragma once

#include <optional>

namespace qdslam::server {

class SignalFd {
 public:
  SignalFd();  // throws qdslam::Error when the mask or the fd cannot be set up
  ~SignalFd();
  SignalFd(const SignalFd&) = delete;
  SignalFd& operator=(const SignalFd&) = delete;

  int fd() const { return fd_; }
  // The next pending signal number, or nullopt when none is pending (never blocks).
  std::optional<int> take();

 private:
  int fd_ = -1;
};

}  // namespace qdslam::server
