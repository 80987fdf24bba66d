// ReconnectingSource (see reconnecting_source.hpp).
#include "server/sources/reconnecting_source.hpp"

#include "core/base/log.hpp"

namespace qdslam::server {

ReconnectingSource::ReconnectingSource(std::unique_ptr<CaptureSource> device, ReconnectPolicy policy)
    : device_(std::move(device)), policy_(policy) {}

void ReconnectingSource::set_health(const std::string& state, const std::string& message) {
  std::lock_guard lock(mutex_);
  health_.state = state;
  health_.message = message;
}

SourceHealth ReconnectingSource::health() const {
  std::lock_guard lock(mutex_);
  return health_;
}

std::vector<std::chrono::milliseconds> ReconnectingSource::scheduled_delays() const {
  std::lock_guard lock(mutex_);
  return {delays_.begin(), delays_.end()};
}

void ReconnectingSource::open() {
  device_->open();
  open_ = true;
  set_health("ok", "");
}

void ReconnectingSource::close() {
  device_->close();
  open_ = false;
}

void ReconnectingSource::interrupt() {
  {
    std::lock_guard lock(mutex_);
    interrupted_ = true;
    wake_.notify_all();
  }
  device_->interrupt();
}

CaptureSource::Result ReconnectingSource::next(std::chrono::milliseconds timeout) {
  if (!open_) {
    const auto now = std::chrono::steady_clock::now();
    if (now < next_attempt_) {
      std::unique_lock lock(mutex_);
      wake_.wait_until(lock, std::min(next_attempt_, now + timeout), [&] { return interrupted_; });
      const bool woken = interrupted_;
      interrupted_ = false;
      if (woken || std::chrono::steady_clock::now() < next_attempt_) return {Status::kTimeout, {}};
    }
    try {
      device_->open();
      open_ = true;
      std::lock_guard lock(mutex_);
      ++health_.reconnects;
      health_.state = "ok";
      health_.message = "reconnected after " + std::to_string(health_.failed_attempts + 1) + " attempt(s)";
      health_.failed_attempts = 0;
      log().info("source: {}: {}", device_->description(), health_.message);
    } catch (const Error& e) {
      std::unique_lock lock(mutex_);
      ++health_.failed_attempts;
      health_.message = e.what();
      if (policy_.max_attempts > 0 && health_.failed_attempts >= static_cast<std::uint64_t>(policy_.max_attempts)) {
        health_.state = "failed";
        const std::string msg =
            "giving up after " + std::to_string(health_.failed_attempts) + " reconnect attempt(s): " + e.what();
        health_.message = msg;
        lock.unlock();
        throw SourceFailedError(msg);
      }
      delay_ = std::min(delay_ * 2, policy_.max);
      next_attempt_ = std::chrono::steady_clock::now() + delay_;
      delays_.push_back(delay_);
      if (delays_.size() > 64) delays_.pop_front();
      log().debug("source: reopen failed ({}); next attempt in {} ms", e.what(), delay_.count());
      return {Status::kTimeout, {}};
    }
  }
  try {
    Result r = device_->next(timeout);
    if (r.status == Status::kFrame) r.frame.sequence = sequence_++;
    if (r.status == Status::kEnd) set_health("finished", "end of the recording");
    return r;
  } catch (const DeviceLostError& e) {
    device_->close();
    open_ = false;
    delay_ = std::min(policy_.initial, policy_.max);
    next_attempt_ = std::chrono::steady_clock::now() + delay_;
    std::lock_guard lock(mutex_);
    health_.state = "reconnecting";
    health_.message = e.what();
    health_.failed_attempts = 0;
    delays_.push_back(delay_);
    if (delays_.size() > 64) delays_.pop_front();
    log().warn("source: {}; reopening in {} ms", e.what(), delay_.count());
    return {Status::kTimeout, {}};
  }
}

}  // namespace qdslam::server
