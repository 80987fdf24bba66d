// Keeps a camera source alive across unplugs: when the device reports DeviceLostError the source
// is closed and reopened with exponential back-off (initial, x2 each failure, capped), while next()
// keeps returning kTimeout so that the capture loop stays responsive to stop requests. The state
// ("ok", "reconnecting", "finished", "failed") and the last error go into the server status.
// The first open() is not retried: a device missing at start is a start-up error.
#pragma once

#include <condition_variable>
#include <deque>
#include <mutex>

#include "server/sources/capture_source.hpp"

namespace qdslam::server {

// Reconnection gave up (reconnect_max_attempts reached).
class SourceFailedError : public IoError {
 public:
  using IoError::IoError;
};

struct ReconnectPolicy {
  std::chrono::milliseconds initial{250};
  std::chrono::milliseconds max{8000};
  int max_attempts = 0;  // 0 = never give up
};

struct SourceHealth {
  std::string state = "ok";           // ok | reconnecting | finished | failed
  std::string message;                // the last error, or how the last reconnect went
  std::uint64_t reconnects = 0;       // successful reopens
  std::uint64_t failed_attempts = 0;  // failed reopen attempts since the device was lost
};

class ReconnectingSource final : public CaptureSource {
 public:
  ReconnectingSource(std::unique_ptr<CaptureSource> device, ReconnectPolicy policy);

  void open() override;
  // Throws SourceFailedError when the policy's attempts are used up.
  Result next(std::chrono::milliseconds timeout) override;
  void close() override;
  void interrupt() override;
  std::string description() const override { return device_->description(); }
  SourceFormat format() const override { return device_->format(); }
  std::optional<CameraIntrinsics> calibration() const override { return device_->calibration(); }
  cv::Mat fov_mask() const override { return device_->fov_mask(); }

  SourceHealth health() const;
  // The back-off delays scheduled since the start (newest last, at most 64): the doubling and the
  // cap are visible here without timing anything.
  std::vector<std::chrono::milliseconds> scheduled_delays() const;

 private:
  void set_health(const std::string& state, const std::string& message);

  std::unique_ptr<CaptureSource> device_;
  ReconnectPolicy policy_;
  bool open_ = false;
  std::uint64_t sequence_ = 0;
  std::chrono::milliseconds delay_{0};
  std::chrono::steady_clock::time_point next_attempt_;

  mutable std::mutex mutex_;  // guards the fields below
  std::condition_variable wake_;
  bool interrupted_ = false;
  SourceHealth health_;
  std::deque<std::chrono::milliseconds> delays_;
};

}  // namespace qdslam::server
