// NavClient: keeps the latest of every topic behind one mutex, signalled on each arrival.
#include "clients/nav_client.hpp"

namespace qdslam::client {

struct NavClient::Latest {
  mutable std::mutex mutex;
  mutable std::condition_variable changed;
  std::optional<StampedPose> pose;
  Clock::time_point pose_received{};
  std::uint64_t pose_sequence = 0;
  std::shared_ptr<const CloudSample> dense, sparse;
  std::optional<transport::Status> status;
  Trajectory keyframes;

  PoseSample pose_sample() const {
    return {*pose, Clock::now() - pose_received, pose_sequence};
  }
};

namespace {

std::shared_ptr<const CloudSample> stored(const std::shared_ptr<const CloudSample>& previous, double stamp,
                                          const PointCloud& cloud) {
  auto c = std::make_shared<CloudSample>();
  c->stamp = stamp;
  c->cloud = cloud;
  c->generation = previous ? previous->generation + 1 : 1;
  c->received = Clock::now();
  return c;
}

}  // namespace

NavClient::NavClient(const transport::DdsOptions& options, std::string client_id)
    : latest_(std::make_shared<Latest>()),
      subscriber_(std::make_unique<transport::SlamSubscriber>(options, std::move(client_id))) {
  // The callbacks hold the shared state, not `this`: they never outlive what they touch.
  auto latest = latest_;
  subscriber_->on_pose([latest](const StampedPose& p) {
    {
      std::lock_guard lock(latest->mutex);
      latest->pose = p;
      latest->pose_received = Clock::now();
      ++latest->pose_sequence;
    }
    latest->changed.notify_all();
  });
  subscriber_->on_dense_cloud([latest](double stamp, const PointCloud& cloud) {
    std::shared_ptr<const CloudSample> previous;
    {
      std::lock_guard lock(latest->mutex);
      previous = latest->dense;
    }
    auto next = stored(previous, stamp, cloud);  // the copy happens outside the lock
    {
      std::lock_guard lock(latest->mutex);
      latest->dense = std::move(next);
    }
    latest->changed.notify_all();
  });
  subscriber_->on_sparse_map([latest](double stamp, const PointCloud& cloud) {
    std::shared_ptr<const CloudSample> previous;
    {
      std::lock_guard lock(latest->mutex);
      previous = latest->sparse;
    }
    auto next = stored(previous, stamp, cloud);
    {
      std::lock_guard lock(latest->mutex);
      latest->sparse = std::move(next);
    }
    latest->changed.notify_all();
  });
  subscriber_->on_status([latest](const transport::Status& s) {
    {
      std::lock_guard lock(latest->mutex);
      latest->status = s;
    }
    latest->changed.notify_all();
  });
  subscriber_->on_keyframes([latest](double, const Trajectory& k) {
    {
      std::lock_guard lock(latest->mutex);
      latest->keyframes = k;
    }
    latest->changed.notify_all();
  });
}

bool NavClient::wait_for_server(std::chrono::milliseconds timeout) { return subscriber_->wait_for_server(timeout); }

std::optional<PoseSample> NavClient::latest_pose() const {
  std::lock_guard lock(latest_->mutex);
  if (!latest_->pose) return std::nullopt;
  return latest_->pose_sample();
}

std::optional<PoseSample> NavClient::wait_for_pose(std::uint64_t after, std::chrono::milliseconds timeout) const {
  std::unique_lock lock(latest_->mutex);
  if (!latest_->changed.wait_for(lock, timeout, [&] { return latest_->pose && latest_->pose_sequence > after; }))
    return std::nullopt;
  return latest_->pose_sample();
}

std::shared_ptr<const CloudSample> NavClient::latest_dense_cloud() const {
  std::lock_guard lock(latest_->mutex);
  return latest_->dense;
}

std::shared_ptr<const CloudSample> NavClient::latest_sparse_map() const {
  std::lock_guard lock(latest_->mutex);
  return latest_->sparse;
}

std::shared_ptr<const CloudSample> NavClient::wait_for_dense_cloud(std::uint64_t after,
                                                                   std::chrono::milliseconds timeout) const {
  std::unique_lock lock(latest_->mutex);
  latest_->changed.wait_for(lock, timeout, [&] { return latest_->dense && latest_->dense->generation > after; });
  return latest_->dense && latest_->dense->generation > after ? latest_->dense : nullptr;
}

std::shared_ptr<const CloudSample> NavClient::wait_for_sparse_map(std::uint64_t after,
                                                                  std::chrono::milliseconds timeout) const {
  std::unique_lock lock(latest_->mutex);
  latest_->changed.wait_for(lock, timeout, [&] { return latest_->sparse && latest_->sparse->generation > after; });
  return latest_->sparse && latest_->sparse->generation > after ? latest_->sparse : nullptr;
}

std::optional<transport::Status> NavClient::latest_status() const {
  std::lock_guard lock(latest_->mutex);
  return latest_->status;
}

Trajectory NavClient::keyframes() const {
  std::lock_guard lock(latest_->mutex);
  return latest_->keyframes;
}

CommandResult NavClient::command(const std::string& command, const std::string& argument,
                                 std::chrono::milliseconds timeout) {
  CommandResult r;
  const auto reply = subscriber_->call(command, argument, timeout);
  if (!reply) return r;
  r.reply = *reply;
  r.outcome = reply->ok ? CommandOutcome::kOk : CommandOutcome::kError;
  return r;
}

}  // namespace qdslam::client
